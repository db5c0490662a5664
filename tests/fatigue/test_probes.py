"""Probes recorded as tap files: MANIFEST.csv and the end-to-end fit."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.fatigue.capacity import simulate_capacity
from bayesmuscle.fatigue.posterior import (
    ProbePosteriors,
    fit_fatigue,
    fit_protocol_manifest,
    simulate_probe_manifest,
)
from bayesmuscle.fatigue.probes import read_probe_manifest
from tests.fatigue.helpers import PI_T_MAX, QUICK, TRUTH, _quiet


def _touch(folder, *names):
    for n in names:
        (folder / n).write_text("x\n")


H = "time_s,state,file,activation"


GOOD_ROWS = [
    "0,relaxed,r1.csv,",
    "0,relaxed,r2.csv,",
    "0,probe,a1.csv,1",
    "0,probe,a2.csv,1",
    "60,probe,b1.csv,0",
    "60,probe,b2.csv,0",
]


def _manifest(tmp_path, header, rows):
    _touch(tmp_path, "r1.csv", "r2.csv", "a1.csv", "a2.csv", "b1.csv", "b2.csv")
    p = tmp_path / "MANIFEST.csv"
    p.write_text("\n".join([header, *rows]) + "\n")
    return p


def test_read_manifest_groups_probes(tmp_path):
    m = read_probe_manifest(_manifest(tmp_path, "time_s,state,file,activation", GOOD_ROWS))
    assert len(m) == 2 and [p.name for p in m.relaxed] == ["r1.csv", "r2.csv"]
    np.testing.assert_array_equal(m.probe_time_s, [0.0, 60.0])
    np.testing.assert_array_equal(m.activation, [1.0, 0.0])
    assert [f.name for f in m.probe_files[1]] == ["b1.csv", "b2.csv"]
    # without the activation column every interval is rest; columns in any order
    rows = [",".join(reversed(r.split(",")[:3])) for r in GOOD_ROWS]
    m2 = read_probe_manifest(_manifest(tmp_path, "file,state,time_s", rows))
    np.testing.assert_array_equal(m2.activation, [0.0, 0.0])


@pytest.mark.parametrize(
    ("header", "rows", "match"),
    [
        ("time_s,state", GOOD_ROWS, "missing column"),
        ("time_s,state,file,actvation", GOOD_ROWS, "unknown column"),
        (H, [*GOOD_ROWS, "30,probe,c.csv,0"], "time decreases"),
        (H, [*GOOD_ROWS[:5], "60,tensed,b2.csv,0"], "unknown state"),
        (H, [*GOOD_ROWS, "90,probe,missing.csv,0"], "not found"),
        (H, [*GOOD_ROWS, "90,probe,a1.csv,0"], "listed twice"),
        (H, [*GOOD_ROWS[:5], "60,probe,b2.csv,1.5"], r"outside \[0, 1\]"),
        (H, [*GOOD_ROWS[:5], "60,probe,b2.csv,1"], "differs"),
        (H, [*GOOD_ROWS[:5], "60,probe,b2.csv,"], "activation is empty"),
        (H, [*GOOD_ROWS[:5], "abc,probe,b2.csv,0"], "not a number"),
        (H, GOOD_ROWS[1:], "1 relaxed tap file"),
        (H, GOOD_ROWS[:5], "only 1 tap file"),
        (H, GOOD_ROWS[:2], "no probe rows"),
        (H, [*GOOD_ROWS[:5], "60,probe"], "expected 4"),
    ],
)
def test_bad_manifests(tmp_path, header, rows, match):
    with pytest.raises(InputError, match=match):
        read_probe_manifest(_manifest(tmp_path, header, rows))


#: the truth lies within this many posterior sds of the mean (~99.7 % if calibrated;
#: four parameters checked, so a 95 % interval would fail by chance ~19 % of the time)
N_SD_MANIFEST = 3.0


@pytest.fixture(scope="module")
def manifest_fit(tmp_path_factory):
    """Four probes of a short protocol, simulated as tap recordings."""
    folder = tmp_path_factory.mktemp("manifest")
    t = np.array([0.0, 60.0, 120.0, 300.0])
    u = np.array([1.0, 1.0, 0.0, 0.0])
    path = simulate_probe_manifest(
        folder, TRUTH, PI_T_MAX, time_s=t, activation=u, k_relaxed=6, k_probe=5, rng=11
    )
    res = _quiet(fit_protocol_manifest, path, state_config=QUICK, rng=2)
    return res, 3.0 * simulate_capacity(t, u, TRUTH)


def test_manifest_end_to_end_recovers_the_protocol(manifest_fit):
    res, pi_true = manifest_fit
    probes = res.probes
    assert res.n_probes == 4 and res.prior_only == ("b0_s", "b1")
    # each probe's state posterior covers its true Pi_T (3 sd)
    z_sd = np.sqrt(np.diag(probes.log1p_cov))
    assert np.all(np.abs(probes.log1p_mean - np.log1p(pi_true)) < 3 * z_sd)
    for name, truth in (
        ("Pi_T_max", PI_T_MAX),
        ("tau_F_s", TRUTH.tau_F_s),
        ("tau_R_s", TRUTH.tau_R_s),
        ("c_inf", TRUTH.c_inf),
    ):
        s = res.summaries[name]
        assert abs(s.mean - truth) <= N_SD_MANIFEST * s.sd, (name, s)
    assert len(probes.diagnostics) == 4


def test_manifest_carries_the_shared_reference_uncertainty(manifest_fit):
    res, _ = manifest_fit
    cov = res.probes.log1p_cov
    corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    off = corr[~np.eye(4, dtype=bool)]
    assert np.all(off > 0.1)  # every probe shares the relaxed reference
    # ignoring that correlation would understate the uncertainty of Pi_T_max
    diag = ProbePosteriors(res.probes.series, res.probes.log1p_mean, np.diag(np.diag(cov)))
    narrow = _quiet(fit_fatigue, diag, rng=2)
    assert res.summaries["Pi_T_max"].sd > 1.05 * narrow.summaries["Pi_T_max"].sd
    assert "log1p_Pi_T_cov" in res.idata.constant_data
