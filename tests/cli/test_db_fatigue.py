"""``bayesmuscle db fatigue``: fatigue curves from stored sessions that follow a protocol."""

from __future__ import annotations

import json
from datetime import datetime, timedelta

import numpy as np
import pytest

from bayesmuscle.cli import main
from bayesmuscle.fatigue import FatigueCurves, simulate_capacity
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle
from bayesmuscle.store import add_session, init_store

PROBE_TIMES_S = np.array([0.0, 60.0, 120.0, 300.0, 600.0])
ACTIVATION = [1.0, 1.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def protocol_db(tmp_path_factory):
    work = tmp_path_factory.mktemp("protocol")
    db = work / "p.db"
    init_store(db)
    curves = FatigueCurves(c_inf=0.3, tau_F_s=60.0, tau_R_s=150.0, b0_s=22.0, b1=-2.0)
    c = simulate_capacity(PROBE_TIMES_S, np.array(ACTIVATION), curves)
    t0 = datetime(2026, 3, 30, 9, 0)
    for i, (t, ci) in enumerate(zip(PROBE_TIMES_S, c, strict=True)):
        scan = simulate_muscle(
            MuscleState(0.16, 3.0 * ci, 15.0), k_relaxed=4, k_tensed=4, snr_db=35, rng=200 + i
        )
        files = save_multiscan(scan, work / f"p{i}")
        add_session(
            db,
            "S01",
            "biceps",
            (t0 + timedelta(seconds=float(t))).isoformat(),
            relaxed=[f for f in files if "relaxed" in f.name],
            tensed=[f for f in files if "tensed" in f.name],
            seed=i,
        )
    return db, c


def test_fit_from_history(protocol_db, capsys):
    db, _ = protocol_db
    args = [
        "db",
        "fatigue",
        "--db",
        str(db),
        "--subject",
        "S01",
        "--muscle",
        "biceps",
        "--activation",
        *map(str, ACTIVATION),
        "--json",
    ]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    lo, hi = out["Pi_T_max"]["hdi95"]
    assert lo < 3.0 < hi
    assert set(out["prior_only"]) >= {"b0_s", "b1"}  # no endurance trials


def test_activation_count_must_match(protocol_db, capsys):
    db, _ = protocol_db
    args = [
        "db",
        "fatigue",
        "--db",
        str(db),
        "--subject",
        "S01",
        "--muscle",
        "biceps",
        "--activation",
        "1",
        "0",
    ]
    assert main(args) == 2
    assert "2 effort(s) given for 5 analysed sessions" in capsys.readouterr().err
