"""``bayesmuscle fatigue``: simulate, fit (series, endurance, manifest), errors, JSON contract."""

from __future__ import annotations

import json
import re

import pytest

from bayesmuscle.cli import build_parser, main
from bayesmuscle.cli import fatigue as cli_fatigue
from bayesmuscle.fatigue.posterior import FATIGUE_PARAMETERS
from bayesmuscle.fatigue.series import read_endurance, read_series
from bayesmuscle.inference import state as state_module
from bayesmuscle.inference.sampling import SamplerConfig, diagnostics_of, load_netcdf

#: A cheap sampler: these tests check the command line, not the statistics
#: (tests/fatigue/test_posterior.py does).
QUICK = SamplerConfig(
    n_walkers=16,
    n_ensembles=2,
    n_warmup=50,
    n_steps=100,
    max_steps=100,
    min_ess=0.0,
    iat_factor=0.0,
    rhat_max=10.0,
    moves="independence",
    progress=False,
    min_draws_per_chain=20,
)
#: the JSON contract: the original keys, in order, then the added "identifiability"
KEYS = [*FATIGUE_PARAMETERS, "diagnostics", "prior_only", "note", "identifiability"]
SERIES_HEAD = "time_s,activation,Pi_T_mean,Pi_T_sd\n"


@pytest.fixture(autouse=True)
def quick_sampler(monkeypatch):
    monkeypatch.setattr(cli_fatigue, "FATIGUE_SAMPLER_CONFIG", QUICK)
    monkeypatch.setattr(state_module, "STATE_SAMPLER_CONFIG", QUICK)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    out = tmp_path_factory.mktemp("fatigue_sim")
    assert (
        main(
            [
                "fatigue",
                "simulate",
                "--out",
                str(out),
                "--tau-f-s",
                "80",
                "--tau-r-s",
                "60",
                "--seed",
                "3",
            ]
        )
        == 0
    )
    return out


def _fit_json(capsys, *args):
    capsys.readouterr()
    assert main(["fatigue", "fit", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_help_has_examples(capsys):
    parser = build_parser()
    for action in ("fit", "simulate"):
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args(["fatigue", action, "--help"])
        assert exit_.value.code == 0
        out = capsys.readouterr().out
        assert "example" in out and "bayesmuscle fatigue" in out, action


def test_simulate_writes_readable_files(sim, tmp_path):
    series = read_series(sim / "SERIES.csv")
    trials = read_endurance(sim / "ENDURANCE.csv")
    assert len(series) == 28 and len(trials) == 4
    truth = json.loads((sim / "truth.json").read_text())
    assert truth["tau_F_s"] == 80.0 and truth["b0_s"] == 21.92  # general joint default
    out = tmp_path / "no_e"
    assert (
        main(
            [
                "fatigue",
                "simulate",
                "--out",
                str(out),
                "--no-endurance",
                "--joint",
                "knee",
                "--hold-s",
                "60",
            ]
        )
        == 0
    )
    assert not (out / "ENDURANCE.csv").exists()
    assert read_series(out / "SERIES.csv").time_s[6] == 60.0


def test_fit_json_contract_with_and_without_endurance(sim, capsys, tmp_path):
    png = tmp_path / "fit.png"
    d = _fit_json(
        capsys,
        "--series",
        str(sim / "SERIES.csv"),
        "--endurance",
        str(sim / "ENDURANCE.csv"),
        "--seed",
        "1",
        "--plot",
        str(png),
    )
    assert list(d) == KEYS
    for name in FATIGUE_PARAMETERS:
        assert set(d[name]) == {"mean", "sd", "hdi95", "median"}
    assert d["prior_only"] == [] and d["note"] is None
    assert isinstance(d["diagnostics"]["converged"], bool)
    assert png.read_bytes()[:4] == b"\x89PNG"
    nc = tmp_path / "fit.nc"
    e = _fit_json(capsys, "--series", str(sim / "SERIES.csv"), "--seed", "1", "--save", str(nc))
    assert list(e) == KEYS
    assert diagnostics_of(load_netcdf(nc)).to_dict() == e["diagnostics"]
    assert e["prior_only"] == ["b0_s", "b1"] and "b0_s and b1 are their priors" in e["note"]
    again = _fit_json(capsys, "--series", str(sim / "SERIES.csv"), "--seed", "1")
    assert again == e  # same seed, same numbers


def test_fit_text_output_says_prior_only(sim, capsys):
    assert main(["fatigue", "fit", "--series", str(sim / "SERIES.csv")]) == 0
    out = capsys.readouterr().out
    assert "tau_F_s" in out and "prior only" in out and "note: b0_s and b1" in out


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ("0,1,3.0,0.1\n20,1,2.5,0.1\n10,0,2.6,0.1\n", "time decreases"),
        ("0,1,3.0,0.1\n10,1,2.5,-0.1\n", "Pi_T_sd -0.1 is not positive"),
        ("0,1.5,3.0,0.1\n10,0,2.5,0.1\n", r"activation 1.5 is outside \[0, 1\]"),
        ("0,1,3.0,abc\n", "not a number"),
    ],
)
def test_bad_series_gives_a_clear_error(tmp_path, capsys, rows, match):
    bad = tmp_path / "SERIES.csv"
    bad.write_text(SERIES_HEAD + rows)
    assert main(["fatigue", "fit", "--series", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bayesmuscle fatigue: error:" in err and str(bad) in err
    assert re.search(match, err), err
    assert "Traceback" not in err


def test_other_bad_inputs(sim, tmp_path, capsys):
    cases = [
        (["fit", "--series", str(tmp_path / "missing.csv")], "no such file"),
        (
            ["fit", "--series", str(sim / "SERIES.csv"), "--endurance", str(sim / "SERIES.csv")],
            "header",
        ),
        (
            [
                "fit",
                "--series",
                str(sim / "SERIES.csv"),
                "--plot",
                str(tmp_path / "nope" / "x.png"),
            ],
            "does not exist",
        ),
        (["fit", "--series", str(sim / "SERIES.csv"), "--seed", "-1"], "non-negative"),
        (["simulate", "--out", str(tmp_path / "s"), "--c-inf", "1.5"], "c_inf must lie"),
        (["simulate", "--out", str(tmp_path / "s"), "--loads", "0.5,1.2"], "loads must lie"),
    ]
    for argv, match in cases:
        assert main(["fatigue", *argv]) == 2, argv
        assert match in capsys.readouterr().err, argv
    with pytest.raises(SystemExit):  # --series and --manifest exclude each other
        main(["fatigue", "fit", "--series", "a.csv", "--manifest", "b.csv"])


def test_fit_from_a_manifest_of_taps(tmp_path, capsys):
    out = tmp_path / "sim"
    assert (
        main(
            [
                "fatigue",
                "simulate",
                "--out",
                str(out),
                "--hold-s",
                "60",
                "--taps",
                "3",
                "--seed",
                "2",
            ]
        )
        == 0
    )
    manifest = out / "taps" / "MANIFEST.csv"
    lines = manifest.read_text().splitlines()
    assert lines[0] == "time_s,state,file,activation"
    # keep three probes to stay fast: the start and the end of the hold (activation 1
    # then 0, so the kept protocol is the same) and one in the rest
    times = sorted({float(r.split(",")[0]) for r in lines[1:] if ",probe," in r})
    keep = {times[0], times[6], times[9]}
    assert (times[6], times[9]) == (60.0, 80.0)
    rows = [r for r in lines[1:] if ",relaxed," in r or float(r.split(",")[0]) in keep]
    small = out / "taps" / "SMALL.csv"
    small.write_text("\n".join([lines[0], *rows]) + "\n")
    d = _fit_json(capsys, "--manifest", str(small), "--seed", "4")
    assert list(d) == KEYS and d["prior_only"] == ["b0_s", "b1"]
    assert 2.0 < d["Pi_T_max"]["mean"] < 4.0  # truth 3
    bad = out / "taps" / "BAD.csv"
    bad.write_text("\n".join([lines[0], *rows[:-1], rows[-1].replace(",probe,", ",tense,")]))
    assert main(["fatigue", "fit", "--manifest", str(bad)]) == 2
    assert "unknown state 'tense'" in capsys.readouterr().err
