"""``bayesmuscle db trend`` and ``bayesmuscle fatigue design`` from the command line."""

from __future__ import annotations

import json
from datetime import datetime, timedelta

import numpy as np
import pytest

from bayesmuscle.cli import main
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle
from bayesmuscle.store import add_session, init_store
from tests.store.helpers import fake_analyze

T0 = datetime(2026, 3, 2, 9, 0)
N_SESSIONS = 5


@pytest.fixture(scope="module")
def trend_db(tmp_path_factory):
    """Five sessions over two weeks, a tensed level that dips in the middle."""
    work = tmp_path_factory.mktemp("trend")
    db = work / "t.db"
    init_store(db)
    for i in range(N_SESSIONS):
        level = 2.5 * (0.85 if i in (2, 3) else 1.0)
        scan = simulate_muscle(
            MuscleState(0.16, level, 15.0), k_relaxed=2, k_tensed=2, snr_db=35, rng=30 + i
        )
        files = save_multiscan(scan, work / f"s{i}")
        add_session(
            db,
            "S01",
            "gastrocnemius",
            (T0 + timedelta(days=3.5 * i)).isoformat(),
            side="L",
            relaxed=[f for f in files if "relaxed" in f.name],
            tensed=[f for f in files if "tensed" in f.name],
            seed=i,
            analyze=fake_analyze,
        )
    load = work / "load.csv"
    rows = [f"{(T0 + timedelta(days=d)).date().isoformat()},{v}" for d, v in ((5, 6), (6, 8))]
    load.write_text("date,load\n" + "\n".join(rows) + "\n")
    return db, load


def _args(db, *extra):
    return [
        "db",
        "trend",
        "--db",
        str(db),
        "--subject",
        "S01",
        "--muscle",
        "gastrocnemius",
        "--side",
        "L",
        *extra,
    ]


def test_trend_json_and_plot(trend_db, capsys, tmp_path):
    db, load = trend_db
    png = tmp_path / "trend.png"
    assert main(_args(db, "--load", str(load), "--json", "--plot", str(png))) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_sessions"] == N_SESSIONS and out["n_loads"] == 2
    for key in ("filtered", "smoothed"):
        m, lo, hi = (np.array(out[key][k]) for k in ("mean", "low95", "high95"))
        assert m.size == N_SESSIONS and np.all(lo < m) and np.all(m < hi)
    assert out["forecast"]["days_to_baseline"] >= 0
    assert "baseline" in out["forecast"]["message"]
    assert png.stat().st_size > 1000
    assert main(_args(db)) == 0
    assert "baseline" in capsys.readouterr().out


def test_trend_bad_inputs_say_file_problem_and_fix(trend_db, capsys, tmp_path):
    db, _ = trend_db
    bad = tmp_path / "bad_load.csv"
    bad.write_text("date,load\n2026-03-05,-4\n")
    assert main(_args(db, "--load", str(bad))) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "negative" in err and "Fix" in err
    args = _args(db)
    args[args.index("S01")] = "S99"
    assert main(args) == 2
    assert "S99" in capsys.readouterr().err
    assert main(_args(db, "--load", str(tmp_path / "missing.csv"))) == 2
    assert "missing.csv" in capsys.readouterr().err


def test_design_cli(capsys, tmp_path):
    plan = tmp_path / "plan.csv"
    argv = [
        "fatigue",
        "design",
        "--hold-s",
        "120",
        "--rest-s",
        "600",
        "--probes",
        "16",
        "--json",
        "--out",
        str(plan),
    ]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_probes"] == 16 and len(out["time_s"]) == 16
    crit = out["expected_sd"]["tau_F_s"] ** 2 + out["expected_sd"]["tau_R_s"] ** 2
    base = out["baseline"]["expected_sd"]
    assert crit <= base["tau_F_s"] ** 2 + base["tau_R_s"] ** 2
    assert plan.read_text().startswith("time_s,activation,Pi_T_mean,Pi_T_sd")
    assert main(["fatigue", "design", "--hold-s", "60", "--rest-s", "60", "--probes", "2"]) == 2
    assert "--probes" in capsys.readouterr().err
    assert (
        main(
            [
                "fatigue",
                "design",
                "--hold-s",
                "60",
                "--rest-s",
                "60",
                "--probes",
                "9",
                "--duty",
                "ten",
            ]
        )
        == 2
    )
