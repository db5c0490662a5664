"""The foundation's subcommands: figure and simulate, and the shared entry point."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bayesmuscle.cli import COMMANDS, build_parser, main
from bayesmuscle.recording import read_tap_csv


def test_every_subcommand_has_help_with_example(capsys):
    parser = build_parser()
    for name in COMMANDS:
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args([name, "--help"])
        assert exit_.value.code == 0
        out = capsys.readouterr().out
        assert "example" in out, name


def test_figures_written(tmp_path):
    f8, f9 = tmp_path / "f8.png", tmp_path / "f9.png"
    assert main(["figure", "universal-curve", "-o", str(f8)]) == 0
    assert main(["figure", "tension-surface", "--pi-t", "6", "-o", str(f9)]) == 0
    assert f8.read_bytes()[:4] == b"\x89PNG"
    assert f9.stat().st_size > 10_000


def test_bad_figure_argument_is_clear(tmp_path, capsys):
    assert main(["figure", "tension-surface", "--pi-t", "-1", "-o", str(tmp_path / "x.png")]) == 2
    assert "Pi_T must be >= 0" in capsys.readouterr().err


def test_simulate_writes_readable_multiscan(tmp_path):
    out = tmp_path / "sim"
    assert main(["simulate", "--out", str(out), "--k", "3", "--seed", "4", "--pi-t", "2"]) == 0
    files = sorted(out.glob("*.csv"))
    assert [f.name for f in files] == [
        f"{s}_0{i}.csv" for s in ("relaxed", "tensed") for i in (1, 2, 3)
    ]
    truth = json.loads((out / "truth.json").read_text())
    assert truth["state"]["Pi_T"] == 2.0
    assert read_tap_csv(files[0]).n_samples == 1280


def test_simulate_rejects_impossible_state(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path), "--pi-d", "1.5"]) == 2
    assert "Pi_d must lie in (0, 1)" in capsys.readouterr().err


def test_console_script_runs():
    res = subprocess.run(
        [sys.executable, "-m", "bayesmuscle.cli", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0 and "bayesmuscle" in res.stdout
