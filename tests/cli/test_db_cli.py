"""``bayesmuscle db``: init, add, history, export, compare, check -- output and errors.

One module fixture stores two sessions (8 + 8 simulated taps each, Pi_T 3.0 then
3.6) through the command line with the real analysis and default sampler settings.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
import sqlite3

import pytest

from bayesmuscle import store
from bayesmuscle.cli import COMMANDS, build_parser, main
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle

SESSIONS = ("2024-05-01T09:30", "2024-05-08T09:30")
ADD_KEYS = {
    "subject",
    "muscle",
    "side",
    "session",
    "session_id",
    "taps",
    "status",
    "analysis_id",
    "reason",
    "posterior",
    "result",
}
SUMMARY_KEYS = {"mean", "sd", "hdi95"}


def _run(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


def _scan(folder, pi_t: float, seed: int):
    ms = simulate_muscle(
        MuscleState(0.16, pi_t, 15.0), k_relaxed=8, k_tensed=8, snr_db=35, rng=seed
    )
    paths = [str(p) for p in save_multiscan(ms, folder)]
    return paths[:8], paths[8:]


def _add_argv(db, session, scan, *extra):
    rel, ten = scan
    return [
        "db",
        "add",
        "--db",
        str(db),
        "--subject",
        "S01",
        "--muscle",
        "gastrocnemius",
        "--side",
        "L",
        "--session",
        session,
        "--relaxed",
        *rel,
        "--tensed",
        *ten,
        "--no-progress",
        *extra,
    ]


@pytest.fixture(scope="module")
def cli_db(tmp_path_factory):
    """A store with two analysed sessions, the JSON of both adds, and the tap files."""
    root = tmp_path_factory.mktemp("cli_db")
    db = root / "store" / "cohort.sqlite"
    assert _run(["db", "init", str(db)])[0] == 0
    scans = [_scan(root / f"s{i}", pi_t, 30 + i) for i, pi_t in enumerate((3.0, 3.6))]
    added = []
    for session, scan in zip(SESSIONS, scans, strict=True):
        code, out = _run(_add_argv(db, session, scan, "--seed", "1", "--json"))
        assert code == 0
        added.append(json.loads(out))
    return db, added, scans


@pytest.fixture
def db_copy(cli_db, tmp_path):
    """A copy of the module store for tests that change it."""
    db = cli_db[0]
    target = tmp_path / "cohort.sqlite"
    shutil.copy(db, target)
    shutil.copytree(store.posteriors_dir(db), store.posteriors_dir(target))
    return target


def _dump(path) -> list[str]:
    with sqlite3.connect(path) as conn:
        return list(conn.iterdump())


def test_db_is_a_command_and_every_subcommand_has_an_example(capsys):
    assert "db" in COMMANDS
    parser = build_parser()
    for sub in ("init", "add", "history", "export", "compare", "check"):
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args(["db", sub, "--help"])
        assert exit_.value.code == 0
        assert "example:\n  bayesmuscle db " + sub in capsys.readouterr().out, sub


def test_add_json(cli_db):
    _, added, _ = cli_db
    first = added[0]
    assert set(first) == ADD_KEYS
    assert first["status"] == "analysed" and first["reason"] is None
    assert first["session"] == "2024-05-01T09:30:00" and first["side"] == "L"
    assert first["taps"]["relaxed"] == {"new": 8, "duplicate": 0, "total": 8}
    result = first["result"]
    assert set(result["Pi_T"]) == SUMMARY_KEYS and set(result["Pi_d"]) == SUMMARY_KEYS
    assert result["model"] == "joint" and result["tensed"]["n_taps"] == 8
    assert first["posterior"].endswith("cohort_posteriors/analysis_000001.nc")


def test_adding_the_same_files_again_changes_nothing(cli_db, db_copy):
    _, _, scans = cli_db
    before = _dump(db_copy)
    code, out = _run(_add_argv(db_copy, "2024-05-01 09:30:00", scans[0], "--seed", "1", "--json"))
    res = json.loads(out)
    assert code == 0 and res["status"] == "already analysed" and res["analysis_id"] == 1
    assert res["taps"]["tensed"] == {"new": 0, "duplicate": 8, "total": 8}
    assert _dump(db_copy) == before


def test_relaxed_only_is_stored_not_analysed(db_copy, tmp_path, capsys):
    ms = simulate_muscle(MuscleState(0.2, 1.0, 12.0), k_relaxed=1, k_tensed=0, rng=3)
    (tap,) = save_multiscan(ms, tmp_path / "one")
    argv = [
        "db",
        "add",
        "--db",
        str(db_copy),
        "--subject",
        "S02",
        "--muscle",
        "biceps",
        "--session",
        "2024-06-01",
        "--relaxed",
        str(tap),
    ]
    code, out = _run([*argv, "--json"])
    res = json.loads(out)
    assert code == 0 and res["status"] == "not analysed" and res["analysis_id"] is None
    assert "tensed" in res["reason"] and res["result"] is None and res["side"] is None
    assert res["taps"]["relaxed"] == {"new": 1, "duplicate": 0, "total": 1}
    assert main(argv) == 0  # again, as text: a note on stderr
    assert "not analysed" in capsys.readouterr().err


def test_add_text_output(cli_db, db_copy, capsys):
    _, _, scans = cli_db
    assert main(_add_argv(db_copy, SESSIONS[1], scans[1], "--seed", "1")) == 0
    out = capsys.readouterr().out
    assert "session 2024-05-08T09:30:00 of S01 gastrocnemius L" in out
    assert "already analysed" in out and "Pi_T" in out


def test_history_json_text_and_plot(cli_db, tmp_path, capsys):
    db, added, _ = cli_db
    png = tmp_path / "figs" / "history.png"
    argv = ["db", "history", "--db", str(db), "--subject", "S01", "--muscle", "gastrocnemius"]
    assert main([*argv, "--json", "--plot", str(png)]) == 0
    hist = json.loads(capsys.readouterr().out)
    assert set(hist) == {"subject", "muscle", "side", "sessions"} and hist["side"] == "L"
    assert [s["session"] for s in hist["sessions"]] == [a["session"] for a in added]
    for s, a in zip(hist["sessions"], added, strict=True):
        assert s["Pi_T"] == a["result"]["Pi_T"] and s["Pi_d"] == a["result"]["Pi_d"]
        assert s["n_taps"] == {"relaxed": 8, "tensed": 8, "probe": 0}
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main([*argv, "--side", "L"]) == 0
    text = capsys.readouterr().out
    assert "2024-05-08T09:30:00" in text and "Pi_T" in text and "[" in text


def test_export_csv(cli_db, tmp_path, capsys):
    db, added, _ = cli_db
    out = tmp_path / "cohort.csv"
    assert main(["db", "export", "--db", str(db), str(out)]) == 0
    assert "wrote 2 analyses" in capsys.readouterr().out
    with open(out, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == store.STORE_CSV_COLUMNS and len(rows) == 2
    assert [float(r["Pi_T_mean"]) for r in rows] == [a["result"]["Pi_T"]["mean"] for a in added]
    assert {r["subject"] for r in rows} == {"S01"} and rows[1]["n_taps_tensed"] == "8"


def test_compare_json_and_text(cli_db, capsys):
    db, added, _ = cli_db
    argv = [
        "db",
        "compare",
        "--db",
        str(db),
        "--subject",
        "S01",
        "--muscle",
        "gastrocnemius",
        "--from",
        "2024-05-01",
        "--to",
        "2024-05-08",
    ]
    assert main([*argv, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"subject", "muscle", "side", "model", "from", "to", "quantities"}
    assert res["from"] == {
        "session": "2024-05-01T09:30:00",
        "analysis_id": 1,
        "converged": added[0]["result"]["diagnostics"]["converged"],
    }
    assert set(res["quantities"]) == {"Pi_T", "Pi_d"}
    c = res["quantities"]["Pi_T"]
    assert set(c) == {
        "threshold",
        "p_change",
        "p_increase",
        "p_decrease",
        "mcse",
        "ratio",
        "from",
        "to",
        "n_draws",
        "fraction_nonpositive_from",
        "change",
        "true_from",
        "true_to",
        "calibration",
        "mdc95",
        "exceeds_mdc95",
    }
    assert set(c["ratio"]) == SUMMARY_KEYS and c["threshold"] == 0.1
    assert all(0 <= c[k] <= 1 for k in ("p_change", "p_increase", "p_decrease"))
    assert c["p_increase"] > 0.5 > c["p_decrease"]  # Pi_T 3.0 -> 3.6 is a 20 % rise
    assert c["to"] == added[1]["result"]["Pi_T"]
    assert main([*argv, "--quantity", "Pi_T", "--threshold", "0.25"]) == 0
    text = capsys.readouterr().out
    assert "P(|change| > 25%)" in text and "Pi_d" not in text.split("\n", 2)[2]


def test_init_and_check(tmp_path, cli_db, capsys):
    new = tmp_path / "new.sqlite"
    assert main(["db", "init", str(new)]) == 0
    assert "created (schema v4)" in capsys.readouterr().out
    assert main(["db", "init", str(new), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["created"] is False
    assert main(["db", "check", "--db", str(cli_db[0]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True


def _error(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("bayesmuscle db: error:")
    return err


def test_bad_input_is_a_clear_error_and_stores_nothing(cli_db, db_copy, tmp_path, capsys):
    _, _, scans = cli_db
    before = _dump(db_copy)
    bad = tmp_path / "tensed_09.csv"
    bad.write_text("time,acc\n0,1\n")
    err = _error(_add_argv(db_copy, "2024-06-01", (scans[1][0], [*scans[1][1], str(bad)])), capsys)
    assert "tensed_09.csv" in err and "time_s,acceleration_m_s2" in err
    err = _error(_add_argv(db_copy, "June 1st", scans[1]), capsys)
    assert "not an ISO 8601 timestamp" in err
    err = _error(_add_argv(db_copy, "2024-06-01", (scans[0][0], scans[1][1])), capsys)
    assert "already stored for S01 gastrocnemius L session 2024-05-01T09:30:00" in err
    assert _dump(db_copy) == before and store.check_store(db_copy).unreferenced_files == ()

    history = ["db", "history", "--subject", "S01", "--muscle", "gastrocnemius", "--db"]
    assert "no such store" in _error([*history, str(tmp_path / "nope.sqlite")], capsys)
    assert "not an SQLite database" in _error([*history, str(bad)], capsys)
    with sqlite3.connect(db_copy) as conn:
        conn.execute("PRAGMA user_version = 7")
    assert "newer bayesmuscle" in _error([*history, str(db_copy)], capsys)
    db = str(cli_db[0])
    err = _error(["db", "history", "--db", db, "--subject", "S1", "--muscle", "x"], capsys)
    assert "did you mean 'S01'" in err
    compare = ["db", "compare", "--db", db, "--subject", "S01", "--muscle", "gastrocnemius"]
    assert "matches 2 sessions" in _error(
        [*compare, "--from", "2024-05", "--to", "2024-05-08"], capsys
    )
    err = _error(
        [*compare, "--from", "2024-05-01", "--to", "2024-05-08", "--threshold", "-1"], capsys
    )
    assert "threshold" in err
    assert "not overwritten" in _error(["db", "init", str(bad)], capsys)
