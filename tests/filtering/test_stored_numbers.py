"""The filter reproduces numbers stored from an earlier implementation.

The reference file ``filter_tap_reference.json`` holds the output of the filter as
it was before its code was split into the ``filtering`` package (one module per
job, named predict and update steps): summaries, the fitted noise and tracks at a
few samples, for three cases (noise fitted with two passes; noise given with one
pass; an indefinite initial covariance that needs repaired factorisations). A
refactoring of the filter must leave them unchanged.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bayesmuscle import ukf
from bayesmuscle.model import ModeParameters
from bayesmuscle.simulate import simulate_tap

#: The same float operations give the same numbers up to the summation order of
#: BLAS and libm (seen: 6e-12 relative on another build); 1e-9 leaves room for that
#: and still fails on any change of the algorithm (those move the 4th-6th digit).
RTOL_STORED = 1e-9
#: Samples at which the tracks are stored.
IDX = (0, 1, 2, 5, 50, 300, 700, 1100, -1)
REFERENCE = json.loads((Path(__file__).parent / "filter_tap_reference.json").read_text())


def _digest(res: ukf.FilterResult) -> dict:
    out: dict = {"log_likelihood": res.log_likelihood, "nis_mean": res.nis_mean}
    for name in ("n", "beta", "f_hz"):
        est = getattr(res, name)
        out[name] = [est.mean, est.sd]
    out["summary_index"] = res.summary_index
    out["repairs"] = res.repairs
    out["noise"] = list(res.noise.to_dict().values())
    for which in ("smoothed", "filtered"):
        tracks = getattr(res, which)
        for f in ("q_m", "q_sd_m", "n", "n_sd", "f_hz", "f_sd_hz", "offset_m_s2"):
            out[f"{which}.{f}"] = [float(getattr(tracks, f)[i]) for i in IDX]
    out["prediction_m_s2"] = [float(res.prediction_m_s2[i]) for i in IDX]
    out["prediction_sd_m_s2"] = [float(res.prediction_sd_m_s2[i]) for i in IDX]
    return out


def _check(name: str, res: ukf.FilterResult) -> None:
    want = REFERENCE[name]
    got = _digest(res)
    assert got.keys() == want.keys()
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=RTOL_STORED, atol=0, err_msg=key)


@pytest.fixture(scope="module")
def rec():
    return simulate_tap(ModeParameters.from_decrement(1.0, 15.0), snr_db=30.0, rng=11)


@pytest.mark.slow
def test_fitted_noise_two_passes_as_stored(rec):
    _check("fitted_two_passes", ukf.filter_tap(rec))


def test_given_noise_one_pass_as_stored():
    fast = simulate_tap(ModeParameters.from_decrement(1.3, 30.0), snr_db=30.0, rng=5)
    noise = ukf.UKFNoise(0.05, 0.02, fast.truth.noise_sd_m_s2)
    _check("given_noise_one_pass", ukf.filter_tap(fast, noise, config=ukf.UKFConfig(passes=1)))


def test_repaired_factorisations_as_stored(rec):
    init = ukf.initial_state(rec)
    P0 = np.array(init.P0)
    P0[0, 1] = P0[1, 0] = 2.0 * math.sqrt(P0[0, 0] * P0[1, 1])  # correlation 2
    res = ukf.filter_tap(
        rec,
        ukf.UKFNoise(1e-5, 1e-5, rec.truth.noise_sd_m_s2),
        config=ukf.UKFConfig(passes=1),
        initial=init._replace(P0=P0),
    )
    assert res.repairs == REFERENCE["repaired"]["repairs"] > 0
    _check("repaired", res)
