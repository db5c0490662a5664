"""Progress bars: on stderr when asked, off with --quiet, --no-progress or without a terminal."""

from __future__ import annotations

import dataclasses
import warnings

import pytest

from bayesmuscle import export
from bayesmuscle.cli import build_parser
from bayesmuscle.errors import ConvergenceWarning
from bayesmuscle.inference.state import STATE_SAMPLER_CONFIG, estimates_from_device

TINY = dataclasses.replace(
    STATE_SAMPLER_CONFIG, n_warmup=10, n_steps=20, max_steps=20, min_ess=0, iat_factor=0
)


def _job():
    taps = estimates_from_device([0.9, 1.0, 1.1, 0.95], [15.0, 15.2, 14.9, 15.1])
    return (taps, None, TINY, 3)


@pytest.fixture(autouse=True)
def _short_runs_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # the tiny run
        yield


@pytest.mark.parametrize(("progress", "shown"), [(True, True), (False, False), (None, False)])
def test_export_fits_bar(progress, shown, capsys):
    # under pytest stderr is not a terminal: None means no bar
    _, res = export._run_fits([], [_job()], 1, progress)
    assert len(res) == 1
    err = capsys.readouterr().err
    assert ("export fits" in err) is shown


@pytest.mark.parametrize("command", ["myoton", "demo", "batch", "db"])
def test_quiet_turns_bars_off(command):
    words = {
        "myoton": ["myoton", "x.csv"],
        "demo": ["demo"],
        "batch": ["batch", "MANIFEST.csv", "--out", "o"],
        "db": [
            *("db", "add", "--db", "s.sqlite", "--subject", "S1", "--muscle", "gastrocnemius"),
            *("--session", "2024-01-01", "--relaxed", "a"),
        ],
    }[command]
    parser = build_parser(command)
    assert parser.parse_args([*words, "--quiet"]).progress is False
    assert parser.parse_args([*words, "--progress"]).progress is True
    assert parser.parse_args(words).progress is None
