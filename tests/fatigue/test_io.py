"""Saving a fatigue posterior: the loaded result equals the saved one."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.fatigue import (
    load_fatigue_result,
    save_fatigue_result,
    simulate_protocol,
)
from bayesmuscle.fatigue.posterior import fit_fatigue
from bayesmuscle.fatigue.probes import ProbePosteriors
from bayesmuscle.inference.sampling import Diagnostics
from tests.fatigue.helpers import PI_T_MAX, QUICK, TRUTH, _quiet


@pytest.fixture(scope="module")
def fit():
    series = simulate_protocol(TRUTH, PI_T_MAX, rng=4)
    z_sd = series.Pi_T_sd / (1.0 + series.Pi_T_mean)
    probes = ProbePosteriors(
        series,
        np.log1p(series.Pi_T_mean),
        np.diag(z_sd**2) + 1e-4,  # a shared reference: every pair correlated
        (("bad.csv", "flat"),),
        (Diagnostics(400.0, 300.0, 1.01, 20.0, 1000, True),) * len(series),
    )
    return _quiet(fit_fatigue, probes, config=QUICK, rng=6)


def _same(a, b):
    assert a.summaries == b.summaries
    assert a.diagnostics.to_dict() == b.diagnostics.to_dict()
    assert (a.prior_only, a.note, a.prior, a.seed) == (b.prior_only, b.note, b.prior, b.seed)
    assert (a.n_probes, a.n_trials) == (b.n_probes, b.n_trials)
    for name in ("Pi_T_max", "tau_F_s", "c"):
        np.testing.assert_array_equal(a.idata.posterior[name], b.idata.posterior[name])
    pa, pb = a.probes, b.probes
    np.testing.assert_array_equal(pa.log1p_cov, pb.log1p_cov)
    np.testing.assert_array_equal(pa.series.Pi_T_sd, pb.series.Pi_T_sd)
    assert pa.rejected == pb.rejected and pa.series.source == pb.series.source
    assert [d.to_dict() for d in pa.diagnostics] == [d.to_dict() for d in pb.diagnostics]


def test_a_saved_fit_loads_equal(fit, tmp_path):
    attrs = dict(fit.idata.posterior.attrs)
    back = load_fatigue_result(save_fatigue_result(fit, tmp_path / "fit.nc"))
    assert dict(fit.idata.posterior.attrs) == attrs  # the caller's idata is left alone
    _same(fit, back)
    assert back.to_dict() == fit.to_dict()
    _same(pickle.loads(pickle.dumps(back)), fit)


def test_loading_another_file_is_refused(tmp_path):
    from bayesmuscle.inference.state import save_state_result
    from tests.inference.helpers import small_state_result

    path = save_state_result(small_state_result(), tmp_path / "state.nc")
    with pytest.raises(InputError, match="not a fatigue result"):
        load_fatigue_result(path)
    with pytest.raises(InputError, match="no such file"):
        load_fatigue_result(tmp_path / "missing.nc")
