"""``bayesmuscle batch``: help, exit statuses, and kill-and-resume in a subprocess."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

import bayesmuscle.inference.state as state_module
from bayesmuscle.cli import main
from tests.batch.helpers import FAST_SETTINGS, HEADER, make_cohort, table

#: The CLI exits 1 when an analysis does not converge; these short runs are for
#: speed, so here they do not judge convergence (exit 0 means every analysis ran).
CLI_SETTINGS = {**FAST_SETTINGS, "min_ess": 0.0, "iat_factor": 0.0, "rhat_max": 1e9}
FAST = dataclasses.replace(state_module.STATE_SAMPLER_CONFIG, **CLI_SETTINGS)

#: Runs the CLI with the FAST sampler (the batch takes the default settings at call
#: time and ships them to the workers inside each task).
DRIVER = (
    "import dataclasses, sys\n"
    "import bayesmuscle.inference.state as s\n"
    f"s.STATE_SAMPLER_CONFIG = dataclasses.replace(s.STATE_SAMPLER_CONFIG, **{CLI_SETTINGS!r})\n"
    "from bayesmuscle.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)
KILL_TIMEOUT_S = 120.0


@pytest.fixture
def fast(monkeypatch):
    monkeypatch.setattr(state_module, "STATE_SAMPLER_CONFIG", FAST)


def test_help_has_the_options_and_an_example(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["batch", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for option in (
        "--out",
        "--workers",
        "--scheduler",
        "--db",
        "--model",
        "--seed",
        "--progress",
        "--no-progress",
        "example:",
    ):
        assert option in out


def test_bad_manifest_exits_2(tmp_path, capsys):
    manifest = tmp_path / "MANIFEST.csv"
    manifest.write_text(f"{HEADER}\nS,m,L,1,relaxed,missing.csv\n")
    assert main(["batch", str(manifest), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "bayesmuscle batch: error:" in err and "line 2: missing.csv" in err
    assert main(["batch", str(manifest), "--out", str(tmp_path), "--workers", "0"]) == 2


def test_a_failed_analysis_exits_1(tmp_path, capsys, fast):
    manifest = make_cohort(tmp_path, n=1)
    with manifest.open("a") as fh:
        fh.write("S7,m,R,1,relaxed,m0/relaxed_01.csv.bak\nS7,m,R,1,tensed,m0/tensed_01.csv.bak\n")
    for name in ("relaxed_01.csv", "tensed_01.csv"):
        (tmp_path / "m0" / f"{name}.bak").write_bytes((tmp_path / "m0" / name).read_bytes())
    out = tmp_path / "out"
    code = main(["batch", str(manifest), "--out", str(out), "--workers", "1", "--no-progress"])
    assert code == 1
    captured = capsys.readouterr()
    assert "2 analyses: 1 done, 0 skipped, 1 failed" in captured.out
    assert "failed: S7 m R 1: relaxed multiscan: only 1 usable tap" in captured.err
    assert table(out)["error"].notna().tolist() == [False, True]


def test_kill_and_resume_loses_nothing(tmp_path, capsys, fast):
    manifest = make_cohort(tmp_path / "data", n=6)
    args = ["batch", str(manifest), "--workers", "1", "--seed", "5", "--no-progress"]
    # uninterrupted run
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    capsys.readouterr()
    # a run killed (with its worker) as soon as its first result is written
    out = tmp_path / "killed"
    records = out / "analyses"
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, *args, "--out", str(out)],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + KILL_TIMEOUT_S
        while not list(records.glob("*.json")):
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no result appeared"
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    first = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in records.glob("*.json")}
    assert 1 <= len(first) < 6
    assert not (out / "results.csv").exists()
    # the rerun skips what was finished and completes the rest
    assert main([*args, "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert f"6 analyses: {6 - len(first)} done, {len(first)} skipped, 0 failed" in summary
    assert {
        p: (p2.stat().st_ino, p2.stat().st_mtime_ns) for p, p2 in ((n, records / n) for n in first)
    } == first
    assert len(list(records.glob("*.json"))) == len(list(records.glob("*.nc"))) == 6
    assert not list(records.glob(".*.tmp"))
    pd.testing.assert_frame_equal(table(out), table(tmp_path / "whole"), check_exact=True)
    pd.testing.assert_frame_equal(
        pd.read_parquet(out / "results.parquet").drop(columns="elapsed_s"),
        pd.read_parquet(tmp_path / "whole" / "results.parquet").drop(columns="elapsed_s"),
    )
