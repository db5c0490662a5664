"""Helpers shared by the store's tests: a fast stand-in analysis, simulated scans,
store dumps."""

from __future__ import annotations

import json
import sqlite3

import numpy as np

from bayesmuscle import store
from bayesmuscle.inference.sampling import Diagnostics, arviz, summarize
from bayesmuscle.inference.state import (
    StateResult,
    TapEstimate,
)
from bayesmuscle.inference.state_result import SUMMARY_VARS
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle


def fake_analyze(relaxed, tensed, *, model="joint", config=None, rng=None) -> StateResult:
    """Synthetic posterior: Pi_d and Pi_T set by the taps' peak accelerations."""
    az = arviz()
    gen = np.random.default_rng(rng)
    peak_r = float(np.mean([np.max(np.abs(r.acceleration_m_s2)) for r in relaxed]))
    peak_t = float(np.mean([np.max(np.abs(r.acceleration_m_s2)) for r in tensed]))
    loc = dict.fromkeys(SUMMARY_VARS, 1.0) | {"Pi_d": 0.1 + 1e-3 * peak_r, "Pi_T": 1e-2 * peak_t}
    post = {k: v * (1 + 0.02 * gen.standard_normal((4, 50))) for k, v in loc.items()}
    diag = Diagnostics(500.0, 500.0, 1.0, 2.0, 50, True)
    idata = az.from_dict(posterior=post)
    idata.posterior.attrs.update(
        {
            "model": model,
            "seed": -1 if rng is None else int(rng),
            "rejected": "[]",
            "diagnostics": json.dumps(diag.to_dict()),
        }
    )

    def est(r):
        return TapEstimate(r.source or "tap", np.zeros(2), np.eye(2), 1.0, 15.0)

    summaries = {k: summarize(v) for k, v in post.items()}
    return StateResult(
        model,
        idata,
        summaries,
        diag,
        tuple(map(est, relaxed)),
        tuple(map(est, tensed)),
        (),
        None,
        rng,
    )


def _scan(folder, pi_t: float, seed: int, k: int = 3):
    ms = simulate_muscle(
        MuscleState(0.16, pi_t, 15.0), k_relaxed=k, k_tensed=k, snr_db=35, rng=seed
    )
    paths = save_multiscan(ms, folder)
    return [str(p) for p in paths[:k]], [str(p) for p in paths[k:]]


def _dump(path) -> list[str]:
    with sqlite3.connect(path) as conn:
        return list(conn.iterdump())


def _add(db, scan, session="2024-05-01T09:30", **kw):
    rel, ten = scan
    kw.setdefault("analyze", fake_analyze)
    return store.add_session(
        db, "S01", "gastrocnemius", session, side="L", relaxed=rel, tensed=ten, **kw
    )
