"""Helpers shared by the batch tests (and the batch CLI tests): small simulated
cohorts, a fast sampler, the results table."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd

from bayesmuscle.inference.state import STATE_SAMPLER_CONFIG
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle

#: A sampler small enough for < 1 s per analysis (2 ensembles x 8 walkers x 50 steps).
FAST_SETTINGS = {
    "n_walkers": 8,
    "n_ensembles": 2,
    "n_warmup": 20,
    "n_steps": 50,
    "max_steps": 50,
    "n_keep": 200,
    "min_draws_per_chain": 10,
}


FAST = dataclasses.replace(STATE_SAMPLER_CONFIG, **FAST_SETTINGS)


SEED = 3


HEADER = "subject,muscle,side,session,state,file"


def make_cohort(root: Path, n: int = 4, taps: int = 2) -> Path:
    """Simulate ``n`` muscles (``taps`` + ``taps``) and write their MANIFEST.csv."""
    lines = [HEADER]
    for i in range(n):
        ms = simulate_muscle(
            MuscleState(0.10 + 0.02 * i, 0.8 + 0.2 * i, 14.0 + i),
            k_relaxed=taps,
            k_tensed=taps,
            snr_db=30.0,
            rng=100 + i,
        )
        side = ("L", "R", "", "L")[i % 4]
        for p in save_multiscan(ms, root / f"m{i}"):
            state = "relaxed" if p.name.startswith("relaxed") else "tensed"
            lines.append(
                f"S{i // 2},gastrocnemius,{side},2024-05-0{1 + i % 2},{state},"
                f"{p.relative_to(root).as_posix()}"
            )
    manifest = root / "MANIFEST.csv"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def _manifest(folder: Path, text: str) -> Path:
    (folder / "a.csv").write_text("x")
    (folder / "b.csv").write_text("x")
    p = folder / "MANIFEST.csv"
    p.write_text(text)
    return p


#: Columns that legitimately differ between runs (wall time).
VOLATILE = ["elapsed_s"]


def table(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv", keep_default_na=True).drop(columns=VOLATILE)
