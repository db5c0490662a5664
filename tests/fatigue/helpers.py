"""Constants and helpers shared by the fatigue-posterior tests."""

from __future__ import annotations

import warnings

from bayesmuscle.errors import ConvergenceWarning
from bayesmuscle.fatigue.capacity import FatigueCurves
from bayesmuscle.inference.sampling import SamplerConfig

TRUTH = FatigueCurves(c_inf=0.12, tau_F_s=90.0, tau_R_s=70.0, b0_s=22.0, b1=-2.0)


PI_T_MAX = 3.0


RTOL_CLOSED = 1e-12  # vectorised recursion vs simulate_capacity: rounding only


#: A cheap sampler for tests that check plumbing rather than accuracy.
QUICK = SamplerConfig(
    n_walkers=16,
    n_ensembles=2,
    n_warmup=50,
    n_steps=100,
    max_steps=100,
    min_ess=0.0,
    iat_factor=0.0,
    rhat_max=10.0,
    moves="independence",
    progress=False,
    min_draws_per_chain=20,
)


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return fn(*args, **kwargs)
