"""Recordings, the tap CSV format and the device-export reader, with every bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.recording import (
    SAMPLING_TOLERANCE,
    Recording,
    check_tap,
    read_device_export,
    read_tap_csv,
    write_tap_csv,
)
from bayesmuscle.simulate import simulate_tap

DATA = Path(__file__).resolve().parents[1] / "data"


def _write(tmp_path, text, name="t.csv", mode="w"):
    p = tmp_path / name
    if mode == "wb":
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def _tap_text(t, a, header="time_s,acceleration_m_s2"):
    return header + "\n" + "".join(f"{ti:.9g},{ai:.9g}\n" for ti, ai in zip(t, a, strict=True))


def test_round_trip(tmp_path, tap_mode):
    rec = simulate_tap(tap_mode, snr_db=30, rng=1)
    path = write_tap_csv(rec, tmp_path / "x.csv")
    back = read_tap_csv(path)
    assert back.fs_hz == pytest.approx(3200.0, rel=1e-9)
    assert back.t0_s == 0.0
    assert back.source == str(path)
    assert np.allclose(back.acceleration_m_s2, rec.acceleration_m_s2, rtol=1e-9, atol=1e-12)
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves nothing behind


def test_recording_is_immutable(tap_mode):
    rec = simulate_tap(tap_mode)
    with pytest.raises(ValueError):
        rec.acceleration_m_s2[0] = 1.0
    with pytest.raises(AttributeError):
        rec.fs_hz = 1.0
    assert rec.replace(tap_duration_s=0.013).tap_duration_s == 0.013
    t, _ = rec.free_oscillation()
    assert t[0] >= rec.tap_duration_s - 1e-12
    assert t[0] - rec.dt_s < rec.tap_duration_s


def test_comments_before_header_are_allowed(tmp_path, tap_mode):
    rec = simulate_tap(tap_mode)
    text = "# device: simulated\n" + _tap_text(rec.time_s, rec.acceleration_m_s2)
    assert read_tap_csv(_write(tmp_path, text)).n_samples == rec.n_samples


# ------------------------------------------------------------------ bad input
def _good(tap_mode):
    rec = simulate_tap(tap_mode, snr_db=30, rng=2)
    return rec.time_s, rec.acceleration_m_s2.copy()


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_tap_csv(tmp_path / "nope.csv")


def test_empty_file(tmp_path):
    with pytest.raises(InputError, match="empty"):
        read_tap_csv(_write(tmp_path, ""))
    with pytest.raises(InputError, match="no samples"):
        read_tap_csv(_write(tmp_path, "time_s,acceleration_m_s2\n"))


def test_misspelt_header_suggests_fix(tmp_path, tap_mode):
    t, a = _good(tap_mode)
    with pytest.raises(InputError, match="did you mean 'acceleration_m_s2'") as err:
        read_tap_csv(_write(tmp_path, _tap_text(t, a, "time_s,acceleraton_m_s2")))
    assert "t.csv" in str(err.value) and "Fix:" in str(err.value)
    with pytest.raises(InputError, match="missing column"):
        read_tap_csv(_write(tmp_path, _tap_text(t, a, "0.0,1.0")))


def test_not_text(tmp_path):
    with pytest.raises(InputError, match="not a text file"):
        read_tap_csv(_write(tmp_path, b"\x89PNG\r\n\x1a\n\x00\x00\x00", mode="wb"))


def test_non_numeric_value_names_line(tmp_path, tap_mode):
    t, a = _good(tap_mode)
    text = _tap_text(t, a).splitlines()
    text[5] = "0.00125,abc"
    with pytest.raises(InputError, match=r"line 6.*'abc' is not a number"):
        read_tap_csv(_write(tmp_path, "\n".join(text)))


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nan_or_inf(tmp_path, tap_mode, bad):
    t, a = _good(tap_mode)
    text = _tap_text(t, a).splitlines()
    text[10] = f"{t[9]:.9g},{bad}"
    with pytest.raises(InputError, match="NaN or infinite"):
        read_tap_csv(_write(tmp_path, "\n".join(text)))


def test_time_not_increasing(tmp_path, tap_mode):
    t, a = _good(tap_mode)
    t = t.copy()
    t[20] = t[19]
    with pytest.raises(InputError, match="does not increase"):
        read_tap_csv(_write(tmp_path, _tap_text(t, a)))


def test_time_not_uniform(tmp_path, tap_mode):
    t, a = _good(tap_mode)
    t = np.delete(t, 100)  # a dropped sample
    a = np.delete(a, 100)
    with pytest.raises(InputError, match="not uniformly sampled"):
        read_tap_csv(_write(tmp_path, _tap_text(t, a)))
    # jitter well inside the tolerance is accepted
    t2, a2 = _good(tap_mode)
    jitter = 0.2 * SAMPLING_TOLERANCE / 3200 * np.sin(np.arange(t2.size))
    assert read_tap_csv(_write(tmp_path, _tap_text(t2 + jitter, a2))).n_samples == t2.size


def test_too_short(tmp_path, tap_mode):
    t, a = _good(tap_mode)
    with pytest.raises(InputError, match=r"two\s+periods"):
        read_tap_csv(_write(tmp_path, _tap_text(t[:600], a[:600])))


def test_flat_signal(tmp_path, tap_mode):
    t, _ = _good(tap_mode)
    with pytest.raises(InputError, match="flat"):
        read_tap_csv(_write(tmp_path, _tap_text(t, np.full(t.size, 0.3))))


def test_clipped_signal(tmp_path, tap_mode):
    t, a = _good(tap_mode)
    rail = 0.6 * a.max()
    with pytest.raises(InputError, match="clipped"):
        read_tap_csv(_write(tmp_path, _tap_text(t, np.minimum(a, rail))))
    # a clean tap is not taken for clipped
    assert read_tap_csv(_write(tmp_path, _tap_text(t, a))).n_samples == t.size


def test_low_sampling_rate():
    rec = Recording(np.sin(np.arange(100)), fs_hz=100.0)
    with pytest.raises(InputError, match="sampling rate"):
        check_tap(rec)


def test_recording_validation():
    with pytest.raises(InputError, match="NaN or inf"):
        Recording([0.0, np.nan, 1.0], fs_hz=3200.0)
    with pytest.raises(InputError, match="one-dimensional"):
        Recording(np.zeros((3, 3)), fs_hz=3200.0)
    with pytest.raises(InputError, match="fs_hz"):
        Recording(np.zeros(10), fs_hz=-1.0)


# -------------------------------------------------------------- device export
def test_bundled_export_reads_into_tidy_table():
    df = read_device_export(DATA / "myoton_export_anon.csv")
    assert len(df) == 2970
    for col in (
        "subject",
        "pattern",
        "object",
        "location",
        "side",
        "state",
        "F_hz",
        "D",
        "S_n_per_m",
        "R_ms",
        "C",
        "tap_time_ms",
        "measurement_time",
        "row",
    ):
        assert col in df.columns
    assert df["F_hz"].dtype == float
    # first data row of the file: "25,7",596,"1,16","10,2","0,73",13
    first = df.iloc[0]
    values = (first.F_hz, first.S_n_per_m, first.D, first.R_ms, first.C)
    assert values == (25.7, 596, 1.16, 10.2, 0.73)
    assert first.measurement_time.day == 9 and first.measurement_time.month == 3
    assert set(df["state"]) == {"Relaxed"}
    assert df["subject"].nunique() == 27


def test_semicolon_export_with_decimal_commas(tmp_path):
    text = (
        "Subject;Pattern;Object;Location;Side;State;Frequency;Stiffness;Decrement\n"
        "S01;P;Biceps;Central;Left;Relaxed;15,2;300;1,21\n"
        "S01;P;Biceps;Central;Left;Contracted;19,8;450;0,95\n"
    )
    df = read_device_export(_write(tmp_path, text))
    assert list(df["F_hz"]) == [15.2, 19.8]
    assert list(df["D"]) == [1.21, 0.95]


def test_export_errors(tmp_path):
    with pytest.raises(InputError, match=r"missing column.*Decrement"):
        read_device_export(_write(tmp_path, "Subject,Frequency,Decrment\nS,1,2\n"))
    with pytest.raises(InputError, match=r"line 3.*not a number"):
        read_device_export(_write(tmp_path, "Subject,Frequency,Decrement\nS,15,1.1\nS,x,1\n"))
    with pytest.raises(InputError, match="must be a positive"):
        read_device_export(_write(tmp_path, "Subject,Frequency,Decrement\nS,15,0\n"))
    with pytest.raises(InputError, match="no taps"):
        read_device_export(_write(tmp_path, "Subject,Frequency,Decrement\n"))
    with pytest.raises(InputError, match="expected 3 fields"):
        read_device_export(_write(tmp_path, "Subject,Frequency,Decrement\nS,15,1,1\n"))


def test_recording_pickles_and_deep_copies():
    import copy
    import pickle

    from bayesmuscle.model import ModeParameters
    from bayesmuscle.simulate import simulate_tap

    rec = simulate_tap(ModeParameters(95.0, 0.15), snr_db=30, rng=1).replace(
        source="a.csv", metadata={"device": "MyotonPRO"}
    )
    for other in (pickle.loads(pickle.dumps(rec)), copy.deepcopy(rec)):
        assert np.array_equal(other.acceleration_m_s2, rec.acceleration_m_s2)
        assert (other.fs_hz, other.t0_s, other.tap_duration_s, other.source) == (
            rec.fs_hz,
            rec.t0_s,
            rec.tap_duration_s,
            rec.source,
        )
        assert dict(other.metadata) == {"device": "MyotonPRO"}
        assert other.truth.beta == rec.truth.beta
        assert not other.acceleration_m_s2.flags.writeable
