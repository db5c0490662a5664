"""Helpers shared by the inference tests: small results built without sampling."""

from __future__ import annotations

import json

import numpy as np

from bayesmuscle.inference.sampling import Diagnostics, arviz, summarize
from bayesmuscle.inference.state import StateResult, TapEstimate
from bayesmuscle.inference.state_result import SUMMARY_VARS


def small_state_result(seed: int = 0) -> StateResult:
    """A two-state result with random draws (2 chains x 20 draws) and one tap per state."""
    gen = np.random.default_rng(seed)
    post = {k: 1.0 + 0.1 * gen.standard_normal((2, 20)) for k in SUMMARY_VARS}
    diag = Diagnostics(40.0, 40.0, 1.0, 2.0, 20, True)
    idata = arviz().from_dict(posterior=post)
    idata.posterior.attrs.update(
        {
            "model": "joint",
            "seed": seed,
            "rejected": "[]",
            "diagnostics": json.dumps(diag.to_dict()),
        }
    )
    summaries = {k: summarize(v) for k, v in post.items()}
    tap = TapEstimate("a.csv", np.array([-1.5, 4.5]), 0.01 * np.eye(2), 1.0, 15.0)
    return StateResult("joint", idata, summaries, diag, (tap,), (tap._replace(source="b.csv"),))
