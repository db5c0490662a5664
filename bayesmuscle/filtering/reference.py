"""The same filter with plain filterpy objects: the published implementation as oracle.

Why a module of its own: the fast forward pass (:mod:`~bayesmuscle.filtering.forward`)
is checked against filterpy's ``UnscentedKalmanFilter`` and ``rts_smoother``; this
slow reference (about 0.3 s per tap) imports filterpy lazily and is used by the
tests and benchmarks only.
"""

from __future__ import annotations

import numpy as np

from ..recording import Recording
from .api import _data
from .model import _fx_point, _hx_point
from .types import _DIM, ReferenceRun, UKFConfig, UKFInitial, UKFNoise

__all__ = ["reference_filterpy"]


def reference_filterpy(
    recording: Recording,
    noise: UKFNoise,
    *,
    config: UKFConfig | None = None,
    initial: UKFInitial | None = None,
) -> ReferenceRun:
    """One pass of the same filter with plain filterpy objects (slow; for checks).

    ``filterpy.kalman.UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` and
    per-sigma-point Python ``fx``/``hx``; the first sample is an update of
    ``(x0, P0)``, then ``predict(); update(z)`` per sample, then filterpy's
    ``rts_smoother``. About 0.3 s per tap.

    Parameters
    ----------
    recording, noise, config, initial
        As in :func:`filter_tap` (a single pass, no noise fit).

    Returns
    -------
    ReferenceRun
    """
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    config = config or UKFConfig()
    rec, _, z, x0, P0 = _data(recording, config, initial)
    dt = rec.dt_s
    pts = MerweScaledSigmaPoints(_DIM, alpha=config.alpha, beta=config.beta, kappa=config.kappa)
    ukf = UnscentedKalmanFilter(dim_x=_DIM, dim_z=1, dt=dt, hx=_hx_point, fx=_fx_point, points=pts)
    ukf.x = x0.copy()
    ukf.P = P0.copy()
    ukf.Q = np.diag(noise.process_variances(dt))
    ukf.R = np.array([[noise.measurement_sd_m_s2**2]])
    N = z.size
    xs = np.empty((N, _DIM))
    Ps = np.empty((N, _DIM, _DIM))
    ll = 0.0
    for k in range(N):
        if k:
            ukf.predict()
        else:
            ukf.sigmas_f = pts.sigma_points(ukf.x, ukf.P)
        ukf.update(np.array([z[k]]))
        ll += float(ukf.log_likelihood)
        xs[k] = ukf.x
        Ps[k] = ukf.P
    x_s, P_s, _ = ukf.rts_smoother(xs, Ps)
    return ReferenceRun(xs, Ps, x_s, P_s, ll)
