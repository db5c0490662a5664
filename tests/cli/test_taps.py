"""``bayesmuscle taps``: the JSON contract, the table, and per-file errors."""

from __future__ import annotations

import json

import pytest

from bayesmuscle.cli import main
from bayesmuscle.model import ModeParameters
from bayesmuscle.recording import write_tap_csv
from bayesmuscle.simulate import simulate_tap

TOP_KEYS = {"file", "device", "beta", "n", "f_hz", "diagnostics"}
#: Keys added by the tap model family; today's keys stay.
NEW_KEYS = {"tap_model", "qc", "residual_checks", "posterior_method", "extra", "models_tried"}
QC_KEYS = {"flags", "reasons"}
CHECK_KEYS = {
    "ljung_box_q",
    "ljung_box_p",
    "ljung_box_lags",
    "ppp",
    "max_abs_z",
    "snr_db",
    "n_positive_peaks",
}
DEVICE_KEYS = {"F_hz", "D", "S_n_per_m", "R_ms", "C"}
SUMMARY_KEYS = {"mean", "sd", "hdi95"}
DIAGNOSTIC_KEYS = {"ess_bulk_min", "rhat_max", "converged"}
#: Posterior mean of beta within this many posterior sd of the simulated truth.
Z_MAX = 3.0


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("taps")
    good = []
    for i, (beta, f_hz) in enumerate([(1.0, 15.0), (0.5, 28.0)]):
        rec = simulate_tap(ModeParameters.from_decrement(beta, f_hz), snr_db=30.0, rng=i)
        good.append((str(write_tap_csv(rec, folder / f"tap{i}.csv")), rec.truth))
    bad = folder / "bad.csv"
    bad.write_text("time_s,acceleraton_m_s2\n0,1\n0.0003125,2\n")
    return good, str(bad)


def _run_json(argv, capsys):
    status = main(argv)
    captured = capsys.readouterr()
    return status, json.loads(captured.out), captured.err


def test_json_contract_and_bad_file_among_good_ones(files, capsys):
    (f0, t0), (f1, t1) = files[0]
    bad = files[1]
    status, out, _ = _run_json(["taps", f0, bad, f1, "--seed", "3", "--json"], capsys)
    assert status != 0
    assert isinstance(out, list) and [e["file"] for e in out] == [f0, bad, f1]
    assert set(out[1]) == {"file", "error"}
    assert "acceleration_m_s2" in out[1]["error"]  # names the misspelt column
    for entry, truth in ((out[0], t0), (out[2], t1)):
        assert set(entry) == TOP_KEYS | NEW_KEYS
        assert set(entry["qc"]) == QC_KEYS and entry["qc"]["flags"] == []
        assert set(entry["residual_checks"]) == CHECK_KEYS
        assert 0.0 <= entry["residual_checks"]["ppp"] <= 1.0
        assert entry["tap_model"].startswith("modes=")
        assert set(entry["device"]) == DEVICE_KEYS
        assert set(entry["diagnostics"]) == DIAGNOSTIC_KEYS
        assert isinstance(entry["diagnostics"]["converged"], bool)
        for name in ("beta", "n", "f_hz"):
            summ = entry[name]
            assert set(summ) == SUMMARY_KEYS and len(summ["hdi95"]) == 2
            assert summ["hdi95"][0] < summ["mean"] < summ["hdi95"][1]
        assert abs(entry["beta"]["mean"] - truth.beta) < Z_MAX * entry["beta"]["sd"]
        assert entry["device"]["S_n_per_m"] > 0


def test_all_good_files_exit_zero_and_seed_reproducible(files, capsys):
    (f0, _), _ = files[0]
    status, a, _ = _run_json(["taps", f0, "--seed", "5", "--json"], capsys)
    assert status == 0
    _, b, _ = _run_json(["taps", f0, "--seed", "5", "--json"], capsys)
    assert a == b


def test_table_without_json(files, capsys):
    (f0, _), _ = files[0]
    bad = files[1]
    status = main(["taps", f0, bad, "--tap-ms", "15", "--probe-mass-kg", "0.04"])
    captured = capsys.readouterr()
    assert status == 1
    assert f0 in captured.out and "beta" in captured.out and "converged" in captured.out
    assert "error" in captured.out
    assert bad in captured.err and "Fix:" in captured.err


def test_missing_file_is_an_error_entry(tmp_path, capsys):
    status, out, _ = _run_json(["taps", str(tmp_path / "none.csv"), "--json"], capsys)
    assert status == 1
    assert "no such file" in out[0]["error"]


def test_bad_option_is_reported(files, capsys):
    (f0, _), _ = files[0]
    assert main(["taps", f0, "--tap-ms", "0"]) == 2
    assert "--tap-ms" in capsys.readouterr().err


def test_help_has_example(capsys):
    with pytest.raises(SystemExit):
        main(["taps", "--help"])
    out = capsys.readouterr().out
    assert "example" in out and "bayesmuscle taps" in out and "posterior" in out


def test_plot_writes_a_figure_and_table_shows_model(files, capsys, tmp_path):
    (f0, _), (f1, _) = files[0]
    out = tmp_path / "taps.png"
    status = main(["taps", f0, f1, "--plot", str(out), "--seed", "2"])
    captured = capsys.readouterr()
    assert status == 0
    assert out.is_file() and out.stat().st_size > 10_000
    assert "model" in captured.out and "QC" in captured.out


def test_spoiled_tap_is_flagged_in_the_json(tmp_path, capsys):
    from bayesmuscle.deviations import Spoil

    rec = simulate_tap(
        ModeParameters.from_decrement(0.9, 18.0),
        snr_db=30.0,
        rng=3,
        spoil=Spoil("spike_burst", time_s=0.08, amplitude_fraction=0.6),
    )
    path = str(write_tap_csv(rec, tmp_path / "spiky.csv"))
    status, out, _ = _run_json(["taps", path, "--json"], capsys)
    assert status == 0
    assert "excessive_noise" in out[0]["qc"]["flags"]
    assert len(out[0]["qc"]["reasons"]) == len(out[0]["qc"]["flags"])
