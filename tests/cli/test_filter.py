"""``bayesmuscle filter``: JSON contract, track CSV, figure, text, bad input."""

from __future__ import annotations

import json

from bayesmuscle.cli import main
from bayesmuscle.cli.filter import TRACK_HEADER

#: The smoothed n lies within this many reported sds of the simulator's truth.
Z_BAND = 3.0


def test_json_track_and_plot(tmp_path, tap_file, tap_mode, capsys):
    track = tmp_path / "out" / "track.csv"
    png = tmp_path / "filter.png"
    rc = main(["filter", str(tap_file), "--json", "--track", str(track), "--plot", str(png)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["file", "n", "beta", "f_hz", "nis_mean", "diverged"]
    assert out["file"] == str(tap_file)
    for key in ("n", "beta", "f_hz"):
        assert set(out[key]) == {"mean", "sd"}
    assert out["diverged"] is False
    assert abs(out["n"]["mean"] - tap_mode.n) <= Z_BAND * out["n"]["sd"]
    assert abs(out["beta"]["mean"] - tap_mode.beta) <= Z_BAND * out["beta"]["sd"]
    assert 0.8 < out["nis_mean"] < 1.2
    lines = track.read_text().splitlines()
    assert lines[0] == "time_s,q_m,q_sd_m,n,n_sd,beta,beta_sd" == ",".join(TRACK_HEADER)
    assert len(lines) - 1 == 1280 - 48  # one row per filtered sample (after the 15 ms tap)
    first = [float(v) for v in lines[1].split(",")]
    assert first[0] == 0.015 and first[4] > 0
    assert sorted(p.name for p in track.parent.iterdir()) == ["track.csv"]  # no temp left
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_text_output(tap_file, capsys):
    assert main(["filter", str(tap_file), "--tap-ms", "15"]) == 0
    out = capsys.readouterr().out
    for word in ("n ", "beta", "f_hz", "NIS mean", "maximum likelihood"):
        assert word in out
    assert "DIVERGED" not in out


def test_bad_input_is_a_clear_error(tmp_path, tap_file, capsys):
    assert main(["filter", str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("time,acc\n0,1\n")
    assert main(["filter", str(bad)]) == 2
    assert "header" in capsys.readouterr().err
    assert main(["filter", str(tap_file), "--tap-ms", "-3"]) == 2
    assert "--tap-ms" in capsys.readouterr().err
    assert main(["filter", str(tap_file), "--track", str(tmp_path)]) == 2
    assert "directory" in capsys.readouterr().err
