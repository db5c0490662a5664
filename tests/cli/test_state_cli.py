"""``bayesmuscle state``: the JSON contract, bad taps, save and plot."""

from __future__ import annotations

import json

import pytest

from bayesmuscle.cli import main
from bayesmuscle.inference.state import load_state_result
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle

SUMMARY_KEYS = {"mean", "sd", "hdi95"}


@pytest.fixture(scope="module")
def scan_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("scan")
    ms = simulate_muscle(MuscleState(0.18, 1.5, 16.0), k_relaxed=4, k_tensed=4, snr_db=35, rng=2)
    save_multiscan(ms, d)
    return d


def test_json_contract(scan_dir, tmp_path, capsys):
    rel = sorted(str(p) for p in scan_dir.glob("relaxed_*.csv"))
    ten = sorted(str(p) for p in scan_dir.glob("tensed_*.csv"))
    bad = tmp_path / "broken.csv"
    bad.write_text("time_s,accel\n0,1\n")
    save, plot = tmp_path / "r.nc", tmp_path / "r.png"
    code = main(
        [
            "state",
            "--relaxed",
            *rel,
            "--tensed",
            *ten,
            str(bad),
            "--seed",
            "1",
            "--json",
            "--save",
            str(save),
            "--plot",
            str(plot),
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["model"] in ("joint", "sls") and out["model_requested"] == "auto"
    elpd = out["auto"]["elpd"]
    assert out["model"] == (
        "joint" if elpd["joint"] > elpd["sls"] + out["auto"]["margin"] else "sls"
    )
    assert len(out["taps"]) == 8 and all(t["used"] for t in out["taps"])
    assert out["excluded"] == [] and isinstance(out["outliers"], list)
    for key in ("Pi_d", "Pi_T", "Pi_T_decrement", "r_alpha"):
        assert set(out[key]) == SUMMARY_KEYS
    for st, k in (("relaxed", 4), ("tensed", 4)):
        assert set(out[st]["beta"]) == SUMMARY_KEYS
        assert set(out[st]["f_hz"]) == SUMMARY_KEYS
        assert out[st]["n_taps"] == k
    assert set(out["loo"]) == {"joint", "shared", "decrement", "sls"}
    assert {"ess_bulk_min", "rhat_max", "converged"} <= set(out["diagnostics"])
    assert out["rejected"][0]["file"] == str(bad)
    assert out["Pi_T"]["hdi95"][0] < 1.5 < out["Pi_T"]["hdi95"][1]
    assert load_state_result(save).summaries["Pi_T"].mean == pytest.approx(out["Pi_T"]["mean"])
    assert plot.stat().st_size > 10_000


def test_shared_model_has_null_r_alpha_and_no_loo(scan_dir, capsys):
    rel = sorted(str(p) for p in scan_dir.glob("relaxed_*.csv"))
    ten = sorted(str(p) for p in scan_dir.glob("tensed_*.csv"))
    assert (
        main(
            [
                "state",
                "--relaxed",
                *rel,
                "--tensed",
                *ten,
                "--model",
                "shared",
                "--no-loo",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["r_alpha"] is None
    assert out["loo"] is None


def test_fewer_than_two_usable_taps(scan_dir, tmp_path, capsys):
    rel = sorted(str(p) for p in scan_dir.glob("relaxed_*.csv"))
    ten = [str(next(scan_dir.glob("tensed_*.csv"))), str(tmp_path / "missing.csv")]
    assert main(["state", "--relaxed", *rel, "--tensed", *ten]) == 2
    err = capsys.readouterr().err
    assert "tensed multiscan" in err
    assert "missing.csv" in err
