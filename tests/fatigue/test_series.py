"""Protocol files (SERIES.csv, ENDURANCE.csv) and the protocol simulators."""

from __future__ import annotations

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.fatigue.capacity import FatigueCurves, probe_pi_t
from bayesmuscle.fatigue.series import (
    ENDURANCE_HEADER,
    SERIES_HEADER,
    EnduranceTrials,
    ProbeSeries,
    benchmark_protocol,
    read_endurance,
    read_series,
    simulate_endurance_trials,
    simulate_protocol,
    write_endurance,
    write_series,
)

CURVES = FatigueCurves(c_inf=0.3, tau_F_s=40.0, tau_R_s=150.0, b0_s=21.92, b1=-1.98)
N_REPS = 200  # simulated protocols for the noise checks
# sd of the sample sd of n standard normals is ~1/sqrt(2n): n = 200 x 28 -> 0.0095
TOL_Z_SD = 0.04
TOL_Z_MEAN = 0.05  # ~3.5 standard errors of the mean of 5600 z-scores
TOL_LOG_SD = 0.08 * 0.1  # sd of log endurance vs 8 % scatter, 4000 draws: ~1.1 % se


def _write(tmp_path, name, text, mode="w"):
    p = tmp_path / name
    if mode == "wb":
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8")
    return p


GOOD_SERIES = "time_s,activation,Pi_T_mean,Pi_T_sd\n0,1,5.0,0.25\n10,1,4.5,0.2\n20,0,4.1,0.2\n"
GOOD_ENDURANCE = "relative_load,endurance_s\n0.3,240\n0.5,85.2\n"


def test_series_round_trip(tmp_path):
    series = simulate_protocol(CURVES, 5.0, rng=1)
    p = write_series(tmp_path / "SERIES.csv", series)
    assert p.read_text().splitlines()[0] == ",".join(SERIES_HEADER)
    back = read_series(p)
    for name in ("time_s", "activation", "Pi_T_mean", "Pi_T_sd"):
        np.testing.assert_array_equal(getattr(back, name), getattr(series, name))
    assert back.source == str(p)


def test_endurance_round_trip(tmp_path):
    trials = simulate_endurance_trials(CURVES, rng=2)
    p = write_endurance(tmp_path / "ENDURANCE.csv", trials)
    assert p.read_text().splitlines()[0] == ",".join(ENDURANCE_HEADER)
    back = read_endurance(p)
    np.testing.assert_array_equal(back.relative_load, trials.relative_load)
    np.testing.assert_array_equal(back.endurance_s, trials.endurance_s)


def test_reader_accepts_comments_blank_lines_bom_and_crlf(tmp_path):
    text = "\ufeff# protocol of 3 probes\r\n" + GOOD_SERIES.replace("\n", "\r\n") + "\r\n\r\n"
    series = read_series(_write(tmp_path, "S.csv", text))
    np.testing.assert_array_equal(series.time_s, [0.0, 10.0, 20.0])
    assert len(series) == 3
    assert len(read_endurance(_write(tmp_path, "E.csv", GOOD_ENDURANCE))) == 2


def test_containers_are_read_only():
    series = ProbeSeries([0.0, 1.0], [1.0, 0.0], [5.0, 4.0], [0.1, 0.1])
    trials = EnduranceTrials([0.5], [80.0])
    for arr in (series.time_s, series.Pi_T_sd, trials.endurance_s):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 2.0


H = "time_s,activation,Pi_T_mean,Pi_T_sd\n"
SERIES_BAD = [
    ("", "empty", None),
    ("\n\n  \n", "empty", None),
    ("time,activation,Pi_T_mean,Pi_T_sd\n0,1,5,0.2\n", "did you mean 'time_s'", None),
    ("time_s,activation,Pi_T_mean\n0,1,5\n", "missing column", None),
    ("0,1,5.0,0.25\n10,1,4.5,0.2\n", "header line is missing", "line 1"),
    (H, "no data rows", None),
    ("time_s;activation;Pi_T_mean;Pi_T_sd\n0;1;5;0.2\n", "semicolon", None),
    (H + "0,1,5,0.2\n10,1,abc,0.2\n", "not a number", "line 3"),
    (H + "0,1,5,0.2\n10,1,4\n", "found 3", "line 3"),
    (H + "0,1,nan,0.2\n", "NaN or infinite", "line 2"),
    (H + "0,1,5,inf\n", "NaN or infinite", "line 2"),
    (H + "0,1,5,0.2\n10,1,4,0.2\n5,0,4,0.2\n", "decreases", "line 4"),
    (H + "0,1,5,0.2\n10,1,4,0.2\n10,0,4,0.2\n", "repeats", "line 4"),
    (H + "0,1,5,0.2\n10,1,4,-0.2\n", "not positive", "line 3"),
    (H + "0,1,5,0\n", "not positive", "line 2"),
    (H + "0,1.2,5,0.2\n", r"outside \[0, 1\]", "line 2"),
    ("# c\n" + H + "0,-0.1,5,0.2\n", r"outside \[0, 1\]", "line 3"),
]


@pytest.mark.parametrize(("text", "match", "where"), SERIES_BAD)
def test_bad_series_files(tmp_path, text, match, where):
    p = _write(tmp_path, "SERIES.csv", text)
    with pytest.raises(InputError, match=match) as info:
        read_series(p)
    assert info.value.source.startswith(str(p))
    if where is not None:
        assert info.value.source.endswith(where)
    assert info.value.fix  # every error says how to fix it


ENDURANCE_BAD = [
    ("relative_load,endurance\n0.5,80\n", "did you mean 'endurance_s'", None),
    ("relative_load,endurance_s\n", "no data rows", None),
    ("relative_load,endurance_s\n0.5,eighty\n", "not a number", "line 2"),
    ("relative_load,endurance_s\n0.5,80\n0,300\n", r"outside \(0, 1\)", "line 3"),
    ("relative_load,endurance_s\n1.0,20\n", r"outside \(0, 1\)", "line 2"),
    ("relative_load,endurance_s\n1.5,20\n", r"outside \(0, 1\)", "line 2"),
    ("relative_load,endurance_s\n0.5,0\n", "not positive", "line 2"),
    ("relative_load,endurance_s\n0.5,-30\n", "not positive", "line 2"),
    ("relative_load,endurance_s\n0.5,nan\n", "NaN or infinite", "line 2"),
]


@pytest.mark.parametrize(("text", "match", "where"), ENDURANCE_BAD)
def test_bad_endurance_files(tmp_path, text, match, where):
    p = _write(tmp_path, "ENDURANCE.csv", text)
    with pytest.raises(InputError, match=match) as info:
        read_endurance(p)
    if where is not None:
        assert info.value.source.endswith(where)


def test_binary_missing_and_directory(tmp_path):
    p = _write(tmp_path, "SERIES.csv", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", mode="wb")
    with pytest.raises(InputError, match="not a text file"):
        read_series(p)
    with pytest.raises(InputError, match="no such file"):
        read_endurance(tmp_path / "missing.csv")
    with pytest.raises(InputError, match="directory"):
        read_series(tmp_path)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"time_s": [0.0, 0.0]}, "repeats"),
        ({"activation": [1.0, 2.0]}, r"outside \[0, 1\]"),
        ({"Pi_T_sd": [0.1, -0.1]}, "not positive"),
        ({"Pi_T_mean": [1.0]}, "unequal length"),
        ({"time_s": [], "activation": [], "Pi_T_mean": [], "Pi_T_sd": []}, "no probes"),
    ],
)
def test_bad_series_container(kwargs, match):
    base = {"time_s": [0.0, 1.0], "activation": [1.0, 0.0], "Pi_T_mean": [5.0, 4.0]}
    base["Pi_T_sd"] = [0.1, 0.1]
    with pytest.raises(InputError, match=match):
        ProbeSeries(**(base | kwargs))


def test_benchmark_protocol_schedule():
    t, act = benchmark_protocol()
    assert t.size == 28
    np.testing.assert_array_equal(t[:13], np.arange(0.0, 121.0, 10.0))
    assert t[-1] == 900.0
    np.testing.assert_array_equal(act[:12], 1.0)  # 0..110 s: hold until the next probe
    np.testing.assert_array_equal(act[12:], 0.0)  # rest from 120 s on
    gaps = np.diff(t[12:])
    assert np.all(np.diff(gaps) >= 0.0)  # growing spacing during rest
    with pytest.raises(ValueError, match="divide"):
        benchmark_protocol(hold_s=125.0)


def test_simulate_protocol_noise_and_reproducibility():
    truth = probe_pi_t(*benchmark_protocol(), CURVES, 5.0)
    a = simulate_protocol(CURVES, 5.0, rng=11)
    b = simulate_protocol(CURVES, 5.0, rng=np.random.default_rng(11))
    np.testing.assert_array_equal(a.Pi_T_mean, b.Pi_T_mean)
    np.testing.assert_allclose(a.Pi_T_sd, 0.05 * truth)
    gen = np.random.default_rng(12)
    z = np.concatenate(
        [
            (simulate_protocol(CURVES, 5.0, rng=gen).Pi_T_mean - truth) / (0.05 * truth)
            for _ in range(N_REPS)
        ]
    )
    assert abs(z.mean()) < TOL_Z_MEAN
    assert abs(z.std() - 1.0) < TOL_Z_SD


def test_simulate_endurance_trials_scatter():
    loads = np.tile([0.2, 0.4, 0.6, 0.8], 1000)
    trials = simulate_endurance_trials(CURVES, loads, scatter=0.08, rng=5)
    log_ratio = np.log(trials.endurance_s / CURVES.endurance_s(loads))
    assert abs(log_ratio.std() - 0.08) < TOL_LOG_SD
    assert abs(log_ratio.mean()) < 3 * 0.08 / np.sqrt(loads.size)
    exact = simulate_endurance_trials(CURVES, [0.3, 0.5], scatter=0.0, rng=0)
    np.testing.assert_allclose(exact.endurance_s, CURVES.endurance_s(np.array([0.3, 0.5])))
    with pytest.raises(ValueError, match=r"\(0, 1\)"):
        simulate_endurance_trials(CURVES, [0.5, 1.0])
