"""Hardening of the tap reader and Recording: time axes, special files, size, bad values."""

from __future__ import annotations

import os
import threading
import tracemalloc

import numpy as np
import pytest

from bayesmuscle.errors import InputError
from bayesmuscle.recording import (
    MAX_ONSET_LAG_S,
    Recording,
    check_tap,
    detect_onset,
    excerpt,
    parse_tap_csv,
    read_input_bytes,
    read_tap_csv,
    read_text,
    tap_inputs,
    unique_by_content,
    write_tap_csv,
)
from bayesmuscle.simulate import simulate_tap

#: Peak traced memory of reading a large tap file, per byte of its samples' arrays
#: (time and acceleration, 16 bytes a sample). Measured 3.5 with 1 MB chunks; the
#: whole-file reader it replaced needed about 60 (217 MB took 2.5-3.9 GB).
MAX_MEMORY_PER_SAMPLE_BYTE = 6.0
#: Onset detection may miss the true onset by this many samples (the rise of a
#: half-sine force from zero is steep but noisy at 30 dB).
ONSET_TOLERANCE_SAMPLES = 2


def _text(t, a) -> str:
    rows = "".join(f"{float(ti)!r},{float(ai)!r}\n" for ti, ai in zip(t, a, strict=True))
    return "time_s,acceleration_m_s2\n" + rows


# ------------------------------------------------------------------ time axis
def test_absolute_times_are_measured_from_the_onset(tap_mode, tmp_path):
    rec = simulate_tap(tap_mode, snr_db=30, rng=3)
    path = tmp_path / "abs.csv"
    path.write_text(_text(rec.time_s + 1000.0, rec.acceleration_m_s2))
    back = read_tap_csv(path)
    assert back.t0_s == 0.0
    assert back.free_start_index == rec.free_start_index  # the forced part is not fitted
    np.testing.assert_array_equal(back.free_oscillation()[1], rec.free_oscillation()[1])
    (note,) = back.metadata["notes"]
    assert "do not start at the tap's onset" in note and "1000 s" in note
    assert back.metadata["file_t0_s"] == pytest.approx(1000.0)
    # times that are from the onset carry no note
    assert "notes" not in read_tap_csv(write_tap_csv(rec, tmp_path / "rel.csv")).metadata


def test_onset_detected_after_a_pre_trigger_baseline(tap_mode):
    rec = simulate_tap(tap_mode, snr_db=30, rng=4)
    noise_sd = float(np.std(rec.acceleration_m_s2[-200:]))
    for k_pre in (0, 5, 60):
        pre = np.random.default_rng(k_pre).normal(0.0, noise_sd, k_pre)
        acc = np.concatenate([pre, rec.acceleration_m_s2])
        assert abs(detect_onset(acc) - k_pre) <= ONSET_TOLERANCE_SAMPLES
        t = 5e8 + np.arange(acc.size) / rec.fs_hz  # a logger's epoch seconds
        back = parse_tap_csv(_text(t, acc).encode(), "pre.csv")
        assert abs(back.t0_s * rec.fs_hz + k_pre) <= ONSET_TOLERANCE_SAMPLES


def test_a_recording_that_starts_long_after_its_onset_is_refused(tap_mode):
    rec = simulate_tap(tap_mode, rng=1).replace(t0_s=1000.0)
    with pytest.raises(InputError, match="not from the onset"):
        check_tap(rec)
    assert rec.replace(t0_s=MAX_ONSET_LAG_S / 2).t0_s > 0  # a late start is allowed


def test_a_huge_tap_duration_does_not_overflow(tap_mode):
    rec = simulate_tap(tap_mode, rng=1).replace(tap_duration_s=1e305)
    assert rec.free_start_index == rec.n_samples
    with pytest.raises(InputError, match="after the tap force ends"):
        check_tap(rec)


# --------------------------------------------------------- what is read at all
def test_special_files_are_refused_before_they_block(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    result: list[BaseException] = []
    worker = threading.Thread(target=lambda: _catch(read_tap_csv, fifo, result), daemon=True)
    worker.start()
    worker.join(10.0)
    assert not worker.is_alive(), "reading a FIFO without a writer blocked"
    assert "nothing written" in str(result[0])
    for path, match in (("/dev/zero", "character device"), (tmp_path, "directory")):
        with pytest.raises(InputError, match=match):
            read_tap_csv(path)
        with pytest.raises(InputError, match=match):
            read_text(path, "a manifest")


def _catch(fn, path, out):
    try:
        fn(path)
    except BaseException as exc:
        out.append(exc)


def test_a_pipe_with_a_writer_is_read_once(tap_mode, tmp_path):
    data = write_tap_csv(simulate_tap(tap_mode, rng=2), tmp_path / "t.csv").read_bytes()
    r, w = os.pipe()
    writer = threading.Thread(target=lambda: (os.write(w, data), os.close(w)))
    writer.start()
    try:
        content = read_input_bytes(f"/dev/fd/{r}", "a tap CSV")
    finally:
        writer.join()
        os.close(r)
    assert content == data
    assert parse_tap_csv(content, "pipe").n_samples == 1280


def test_a_large_file_is_read_in_bounded_memory(tmp_path):
    n = 200_000
    t = np.arange(n) / 20_000.0
    a = np.sin(2 * np.pi * 15.0 * t) * np.exp(-3.0 * t) + 1e-3 * np.cos(7.0 * t)
    path = tmp_path / "long.csv"
    np.savetxt(
        path,
        np.column_stack([t, a]),
        fmt="%.9g",
        delimiter=",",
        header="time_s,acceleration_m_s2",
        comments="",
    )
    tracemalloc.start()
    try:
        rec = read_tap_csv(path, check=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert rec.n_samples == n and rec.fs_hz == pytest.approx(20_000.0)
    assert peak / (16 * n) < MAX_MEMORY_PER_SAMPLE_BYTE


def test_a_bad_row_deep_in_a_large_file_is_located(tmp_path):
    n = 60_000  # several reading chunks
    lines = [f"{k / 3200:.9g},{np.sin(k / 10):.6g}" for k in range(n)]
    lines[45_000] = "14.0625,abc"
    (tmp_path / "x.csv").write_text("time_s,acceleration_m_s2\n" + "\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"line 45002: acceleration_m_s2 value 'abc'"):
        read_tap_csv(tmp_path / "x.csv")


# ---------------------------------------------------------------- bad values
def test_absurd_accelerations_are_refused(tap_mode, tmp_path):
    rec = simulate_tap(tap_mode, rng=1)
    acc = rec.acceleration_m_s2.copy()
    acc[100] = 1e300
    path = tmp_path / "big.csv"
    path.write_text(_text(rec.time_s, acc))
    with pytest.raises(InputError, match="beyond any accelerometer's range"):
        read_tap_csv(path)


def test_recording_refuses_what_is_not_a_tap():
    with pytest.raises(InputError, match="complex"):
        Recording(np.ones(10) * (1 + 1j), fs_hz=3200.0)
    with pytest.raises(InputError, match="path or text"):
        Recording("tap.csv", fs_hz=3200.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="tap_duration_s must be a number"):
        Recording(np.ones(10), fs_hz=3200.0, tap_duration_s="0.015")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="tap_duration_s"):
        read_tap_csv("x.csv", tap_duration_s="15")  # type: ignore[arg-type]


def test_tap_inputs_refuse_a_single_path_and_non_taps(tap_mode):
    rec = simulate_tap(tap_mode, rng=1)
    with pytest.raises(InputError, match="single path"):
        tap_inputs("relaxed_01.csv", "relaxed")
    with pytest.raises(InputError, match=r"relaxed\[1\].*type int"):
        tap_inputs([rec, 3], "relaxed")
    with pytest.raises(InputError, match="ndarray"):
        tap_inputs([np.zeros(5)], "tensed")
    with pytest.raises(InputError, match="list of taps"):
        tap_inputs(rec, "tensed")
    assert tap_inputs((rec, "a.csv"), "relaxed") == [rec, "a.csv"]


def test_duplicates_by_content(tap_mode, tmp_path):
    a = write_tap_csv(simulate_tap(tap_mode, snr_db=30, rng=1), tmp_path / "a.csv")
    b = write_tap_csv(simulate_tap(tap_mode, snr_db=30, rng=2), tmp_path / "b.csv")
    copy = tmp_path / "copy.csv"
    copy.write_bytes(a.read_bytes())
    kept, dups = unique_by_content([a, b, copy, a])
    assert [p for p, _ in kept] == [str(a), str(b)]
    assert dups == [(str(copy), str(a)), (str(a), str(a))]


# ---------------------------------------------------------- quoting contents
def test_errors_quote_no_more_than_a_short_excerpt(tmp_path):
    secret = "root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n"
    (tmp_path / "passwd").write_text(secret)
    with pytest.raises(InputError) as err:
        read_tap_csv(tmp_path / "passwd")
    assert "root:x" not in str(err.value) and "/bin/bash" not in str(err.value)
    long = "x" * 500 + "\x1b[31m"
    assert len(excerpt(long)) <= 26 and "\x1b" not in excerpt(long)
    (tmp_path / "t.csv").write_text("time_s,acceleration_m_s2\n0.0," + "9" * 400 + "z\n")
    with pytest.raises(InputError) as err:
        read_tap_csv(tmp_path / "t.csv")
    assert len(str(err.value)) < 200
