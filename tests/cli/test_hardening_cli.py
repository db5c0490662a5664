"""Hardening of the command line: start-up, bad arguments before work, exit codes, JSON errors."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import bayesmuscle.inference.state as state_module
import bayesmuscle.inference.tap as tap_module
from bayesmuscle._parallel import cores
from bayesmuscle.cli import COMMANDS, HELP, build_parser, main
from bayesmuscle.cli._common import check_workers
from bayesmuscle.model import ModeParameters
from bayesmuscle.recording import write_tap_csv
from bayesmuscle.simulate import simulate_tap

#: Modules the start-up of ``--help`` must not import (each takes 0.3-3 s).
HEAVY = (
    "arviz",
    "xarray",
    "matplotlib",
    "pandas",
    "scipy.stats",
    "scipy.signal",
    "emcee",
    "h5netcdf",
    "filterpy",
)
#: Start-up contract: ``bayesmuscle --help`` at most this many times ``import numpy``
#: (each the fastest of RUNS runs in the same test, so load slows both alike).
MAX_STARTUP_RATIO = 3.0
RUNS = 3
#: Short runs that do not judge convergence (the exit status then says whether it ran).
QUICK = dataclasses.replace(
    state_module.STATE_SAMPLER_CONFIG,
    n_walkers=8,
    n_ensembles=2,
    n_warmup=50,
    n_steps=150,
    max_steps=150,
    n_keep=400,
    min_draws_per_chain=10,
    min_ess=0.0,
    iat_factor=0.0,
    rhat_max=1e9,
)


def _python(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, check=False
    )


def _imported(argv: list[str]) -> set[str]:
    code = (
        "import sys\nfrom bayesmuscle.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        "sys.stderr.write('\\n'.join(sys.modules))"
    )
    res = _python("-c", code)
    return set(res.stderr.split("\n"))


@pytest.mark.parametrize(
    "argv", [["--help"], ["taps", "--help"], ["state", "--help"], ["db", "init", "{tmp}"]]
)
def test_start_up_imports_nothing_heavy(argv, tmp_path):
    modules = _imported([a.format(tmp=tmp_path / "new.db") for a in argv])
    assert "bayesmuscle.cli" in modules
    assert not [m for m in HEAVY if m in modules]


def _fastest(*commands: list[str]) -> list[float]:
    """The fastest of RUNS runs of each command, interleaved so that load hits all alike."""
    best = [float("inf")] * len(commands)
    for _ in range(RUNS):
        for i, args in enumerate(commands):
            t0 = time.perf_counter()
            _python(*args)
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


@pytest.mark.slow
def test_help_starts_within_three_numpy_imports():
    numpy_s, help_s, taps_s = _fastest(
        ["-c", "import numpy"],
        ["-m", "bayesmuscle", "--help"],
        ["-m", "bayesmuscle", "taps", "--help"],
    )
    assert help_s <= MAX_STARTUP_RATIO * numpy_s, (help_s, numpy_s)
    assert taps_s <= MAX_STARTUP_RATIO * numpy_s, (taps_s, numpy_s)


def test_listed_help_matches_the_subcommands():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps == {name: HELP[name] for name in COMMANDS}


# ---------------------------------------------------------------- the inputs
@pytest.fixture
def taps(tmp_path):
    """Two relaxed and two tensed simulated taps."""
    files = {}
    for state, beta, f in (("relaxed", 1.0, 15.0), ("tensed", 0.6, 20.0)):
        for i in range(2):
            rec = simulate_tap(ModeParameters.from_decrement(beta, f), snr_db=30, rng=10 + i)
            files.setdefault(state, []).append(
                str(write_tap_csv(rec, tmp_path / f"{state}_{i}.csv"))
            )
    return files


def _state_args(taps, *extra):
    return ["state", "--relaxed", *taps["relaxed"], "--tensed", *taps["tensed"], *extra]


def _files_under(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file()}


# ------------------------------------------- bad arguments, before any work
def test_bad_arguments_exit_2_before_any_work(tmp_path, taps, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    (tmp_path / "a_dir").mkdir()
    tap = taps["relaxed"][0]
    cases = [
        (["taps", tap, "--tap-ms", "1e308"], "--tap-ms"),
        (_state_args(taps, "--save", str(tmp_path / "a_dir")), "is a directory"),
        (_state_args(taps, "--save", str(a_file / "x.nc")), "under a file"),
        (_state_args(taps, "--plot", str(tmp_path / "x.docx")), "unsupported extension"),
        (_state_args(taps, "--tap-ms", "nan"), "--tap-ms"),
        (["filter", tap, "--track", str(a_file / "x.csv")], "under a file"),
        (["filter", tap, "--plot", str(tmp_path / "out") + "/"], "names a folder"),
        (["batch", tap, "--out", str(a_file)], "not a folder"),
        (["batch", tap, "--out", str(tmp_path / "b"), "--workers", "0"], "--workers"),
        (["simulate", "--out", str(a_file)], "not a folder"),
        (["simulate", "--out", str(tmp_path / "s1"), "--fs-hz", "100"], "sampling rate"),
        (["simulate", "--out", str(tmp_path / "s2"), "--snr-db", "nan"], "--snr-db"),
        (["simulate", "--out", str(tmp_path / "s3"), "--pi-t", "inf"], "--pi-t"),
        (["figure", "tension-surface", "--pi-t", "inf", "-o", str(tmp_path / "f.png")], "Pi_T"),
        (["figure", "universal-curve", "-o", str(tmp_path / "f") + "/"], "names a folder"),
        (["demo", "--workers", "0", "--out", str(tmp_path / "d")], "--workers"),
        (["taps", tap, "--seed", str(2**63)], "below 2^63"),
        (["db", "export", "--db", str(tmp_path / "x.db"), "/dev/null"], "regular file"),
        (["myoton", tap, "--csv", str(a_file / "x")], "under a file"),
        (["myoton", tap, "--workers", "0"], "--workers"),
    ]
    before = _files_under(tmp_path)
    for argv, match in cases:
        assert main(argv) == 2, argv
        assert match in capsys.readouterr().err, argv
    assert _files_under(tmp_path) == before  # nothing written, nothing analysed


def test_json_errors_are_json(tmp_path, taps, capsys):
    assert main(["taps", taps["relaxed"][0], "--tap-ms", "-1", "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert set(out["error"]) == {"source", "problem", "fix"}
    assert out["error"]["source"] == "--tap-ms"
    with pytest.raises(SystemExit) as exit_:  # a usage error from argparse
        main(["state", "--relaxed", "a.csv", "--json"])
    assert exit_.value.code == 2
    assert "tensed" in json.loads(capsys.readouterr().out)["error"]["problem"]


def test_an_unexpected_failure_is_one_line_and_exit_1(monkeypatch, taps, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(tap_module, "analyze_tap", broken)
    monkeypatch.setattr(state_module, "analyze_state", broken)
    assert main(_state_args(taps, "--json")) == 1
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "boom" in captured.err
    assert "boom" in json.loads(captured.out)["error"]["problem"]


def test_a_full_disk_is_a_clear_exit_2(monkeypatch, tmp_path, capsys):
    import bayesmuscle.simulate as simulate_module

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "s" / "relaxed_01.csv"))

    monkeypatch.setattr(simulate_module, "save_multiscan", full)
    assert main(["simulate", "--out", str(tmp_path / "s"), "--k", "2"]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err


# ------------------------------------------------------------ special inputs
def test_special_and_absurd_tap_files(tmp_path, taps, capsys):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    big = tmp_path / "big.csv"
    lines = Path(taps["relaxed"][0]).read_text().splitlines()
    lines[50] = lines[50].split(",")[0] + ",1e300"
    big.write_text("\n".join(lines) + "\n")
    assert main(["taps", str(fifo), "/dev/zero", str(big), "--json"]) == 1
    entries = json.loads(capsys.readouterr().out)
    assert "nothing written" in entries[0]["error"]
    assert "character device" in entries[1]["error"]
    assert "beyond any accelerometer's range" in entries[2]["error"]


# ------------------------------------------------------------- exit statuses
@pytest.mark.slow
def test_taps_exit_1_when_not_converged(monkeypatch, tmp_path, capsys):
    quick = dataclasses.replace(
        tap_module.TAP_SAMPLER_CONFIG, n_warmup=50, n_steps=100, max_steps=100
    )
    monkeypatch.setattr(tap_module, "TAP_SAMPLER_CONFIG", quick)
    low = simulate_tap(ModeParameters.from_decrement(0.05, 15.0), snr_db=30, rng=1)
    path = write_tap_csv(low, tmp_path / "low.csv")
    assert main(["taps", str(path), "--json"]) == 1
    (entry,) = json.loads(capsys.readouterr().out)
    assert entry["diagnostics"]["converged"] is False


def test_state_counts_a_file_given_twice_once(monkeypatch, taps, tmp_path, capsys):
    monkeypatch.setattr(state_module, "STATE_SAMPLER_CONFIG", QUICK)
    copy = tmp_path / "copy_of_relaxed_0.csv"
    copy.write_bytes(Path(taps["relaxed"][0]).read_bytes())
    twice = {**taps, "relaxed": [*taps["relaxed"], str(copy), taps["relaxed"][0]]}
    assert main(_state_args(twice, "--no-loo", "--json")) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert len(out["duplicates"]) == 2
    assert {d["same_as"] for d in out["duplicates"]} == {taps["relaxed"][0]}
    assert out["relaxed"]["n_taps"] == 2 and out["tensed"]["n_taps"] == 2
    assert "counted once" in captured.err
    both = {**taps, "tensed": [*taps["tensed"], taps["relaxed"][1]]}
    assert main(_state_args(both, "--no-loo")) == 2
    assert "relaxed or tensed, not both" in capsys.readouterr().err


def test_workers_are_capped_at_the_cores():
    assert check_workers(10**6) == cores()
    assert check_workers(None) is None
    assert check_workers(1) == 1


def _leaves(parser, path=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield " ".join(path), parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


def test_every_command_has_json():
    missing = [
        name
        for name, p in _leaves(build_parser())
        if "--json" not in {o for a in p._actions for o in a.option_strings}
    ]
    assert missing == []


def test_myoton_csv_into_a_folder(tmp_path):
    from bayesmuscle.cli.myoton import _csv_paths

    assert _csv_paths(str(tmp_path) + "/") == (tmp_path / "conditions.csv", tmp_path / "pairs.csv")
    prefix = tmp_path / "run1"
    assert _csv_paths(str(prefix))[0] == tmp_path / "run1_conditions.csv"
