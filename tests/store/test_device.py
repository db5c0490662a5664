"""Device exports in the store: schema v4, store_export, dedupe, rollback, history, CLI.

One module fixture analyses subject S04 of the anonymised export (4 pairs "F. TLB
Prone L2-3/L4-5" -> "F. TLB Sit. ...", left and right; a few seconds); tests that
only need the store's mechanics store subsets of its pairs (one netCDF each).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from bayesmuscle import store
from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from bayesmuscle.export import analyze_export
from bayesmuscle.inference.sampling import summarize
from bayesmuscle.model import MuscleState
from bayesmuscle.recording import read_device_export
from bayesmuscle.simulate import save_multiscan, simulate_muscle

EXPORT = Path(__file__).resolve().parents[2] / "data" / "myoton_export_anon.csv"
SUBJECT = "S04"
#: The sites of S04's pairs (export_muscle_name) and the date of its visit.
L23, L45 = "Lumbar Fascia Central F. TLB L2-3", "Lumbar Fascia Central F. TLB L4-5"
SESSION = "2026-03-19T00:00:00"
DEVICE = store.SOURCES[1]


def _dump(path) -> list[str]:
    with sqlite3.connect(path) as conn:
        return list(conn.iterdump())


def _files(path) -> list[str]:
    return sorted(p.name for p in store.posteriors_dir(path).iterdir())


def _schema(path) -> dict[str, str]:
    with sqlite3.connect(path) as conn:
        rows = conn.execute("SELECT name, sql FROM sqlite_master WHERE sql IS NOT NULL")
        return {name: " ".join(sql.split()) for name, sql in rows}


def _run(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


@pytest.fixture(scope="module")
def analysis():
    """S04 of the export, paired by Pattern (Prone -> Sit.), seed 1."""
    return analyze_export(
        EXPORT,
        pair_by="pattern",
        reference="Prone",
        loaded="Sit.",
        select=lambda d: d[d.subject == SUBJECT],
        rng=1,
    )


def _first(analysis, n: int = 1):
    """The analysis with only its first ``n`` pairs (fewer netCDF files to write)."""
    return analysis._replace(pairs=analysis.pairs.iloc[:n], pair_keys=analysis.pair_keys[:n])


def _redated(analysis, day: str):
    """The analysis as if its taps had been measured on ``day`` (a table made by hand)."""
    from bayesmuscle.export import CONDITION_KEYS

    i = CONDITION_KEYS.index("date")

    def key(k):
        return (*k[:i], day, *k[i + 1 :])

    def rekey(k):  # a condition's key, or a pair's (reference key, loaded key)
        return (key(k[0]), key(k[1])) if isinstance(k[0], tuple) else key(k)

    return analysis._replace(
        conditions=analysis.conditions.assign(date=day),
        pairs=analysis.pairs.assign(date=day),
        results={rekey(k): v for k, v in analysis.results.items()},
        device={key(k): v for k, v in analysis.device.items()},
        multiscans={key(k): v for k, v in analysis.multiscans.items()},
        pair_keys=tuple((key(r), key(t)) for r, t in analysis.pair_keys),
        source={},
    )


def _pair_result(analysis, i: int = 0):
    return analysis.results[analysis.pair_keys[i]]


@pytest.fixture(scope="module")
def stored(tmp_path_factory, analysis):
    """A store holding the whole S04 export, and what store_export returned."""
    db = tmp_path_factory.mktemp("stored") / "cohort.sqlite"
    store.init_store(db)
    return db, store.store_export(db, analysis, source=EXPORT, seed=1)


@pytest.fixture
def db_copy(stored, tmp_path):
    db = stored[0]
    target = tmp_path / "cohort.sqlite"
    shutil.copy(db, target)
    shutil.copytree(store.posteriors_dir(db), store.posteriors_dir(target))
    return target


@pytest.fixture
def new_db(tmp_path):
    db = tmp_path / "new.sqlite"
    store.init_store(db)
    return db


def _taps(folder):
    ms = simulate_muscle(MuscleState(0.16, 3.0, 15.0), k_relaxed=3, k_tensed=3, snr_db=35, rng=5)
    paths = [str(p) for p in save_multiscan(ms, folder)]
    return paths[:3], paths[3:]


# ---------------------------------------------------------------------------
# schema v4 and the v2 -> v3 -> v4 migrations
# ---------------------------------------------------------------------------


def test_v2_store_migrates_to_v4_with_backup(tmp_path, monkeypatch, analysis):
    """A store written by this code at schema v2 (tap data in it) is migrated to v4."""
    path = tmp_path / "old.sqlite"
    rel, ten = _taps(tmp_path / "taps")
    with monkeypatch.context() as m:  # the code path of a v2 release: migrations up to v2
        m.setattr(store.schema, "SCHEMA_VERSION", 2)
        no_device = tuple(t for t in store._TABLES if not t.startswith("device_"))
        m.setattr(store.connection, "_TABLES", no_device)
        assert store.init_store(path).schema_version == 2
        added = store.add_session(
            path,
            SUBJECT,
            "gastrocnemius",
            "2026-03-01",
            side="L",
            relaxed=rel,
            tensed=ten,
            notes="v2 notes",
            analyze=lambda r, t, **kw: _pair_result(analysis),
        )
    assert added.status == "analysed"
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == 2
    assert "device_analyses" not in _schema(path)
    before, files = _dump(path), _files(path)

    info = store.store_info(path)  # opening it migrates it
    assert info.schema_version == store.SCHEMA_VERSION == 4
    assert info.counts["analyses"] == 1 and info.counts["device_analyses"] == 0
    assert info.counts["device_conditions"] == 0
    assert _dump(tmp_path / "old.sqlite.v2.bak") == before  # the v2 store as it was
    assert _files(path) == files
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    # the migrated store has exactly the schema of a new one (v1 -> v2 -> v3 -> v4)
    fresh = tmp_path / "fresh.sqlite"
    store.init_store(fresh)
    assert _schema(path) == _schema(fresh)
    # the old data is intact and the new table works
    hist = store.history(path, SUBJECT, "gastrocnemius")
    assert [(r.analysis_id, r.notes, r.source) for r in hist.rows] == [(1, "v2 notes", "taps")]
    res = store.store_export(path, _first(analysis), source=EXPORT, seed=1)
    assert res.added == 1 and store.check_store(path).ok
    assert res.conditions_added == len(analysis.conditions) == 8
    again = store.add_session(
        path,
        SUBJECT,
        "gastrocnemius",
        "2026-03-01",
        side="L",
        relaxed=rel,
        tensed=ten,
        analyze=None,
    )
    assert again.status == "already analysed"


def test_a_new_store_goes_through_every_migration(tmp_path, monkeypatch):
    calls = []
    for v, step in list(store._MIGRATIONS.items()):

        def recorded(conn, v=v, step=step):
            calls.append(v)
            step(conn)

        monkeypatch.setitem(store._MIGRATIONS, v, recorded)
    info = store.init_store(tmp_path / "new.sqlite")
    assert calls == [1, 2, 3] and info.created and info.schema_version == 4
    assert not list(tmp_path.glob("*.bak"))  # a new store is not backed up
    names = set(_schema(tmp_path / "new.sqlite"))
    assert {
        "device_analyses",
        "device_analyses_identity",
        "device_analyses_by_session",
        "device_conditions",
        "device_conditions_identity",
        "device_conditions_by_session",
    } <= names


def test_a_v4_store_is_refused_by_v3_code(new_db, monkeypatch):
    before = _dump(new_db)
    monkeypatch.setattr(store.schema, "SCHEMA_VERSION", 3)
    with pytest.raises(InputError, match=r"newer bayesmuscle.*schema v4.*knows schema v3"):
        store.store_info(new_db)
    assert _dump(new_db) == before


# ---------------------------------------------------------------------------
# naming
# ---------------------------------------------------------------------------


def test_export_muscle_name():
    name = store.export_muscle_name
    assert name("Lumbar Fascia", "Central", "F. TLB Prone L2-3", "F. TLB Sit. L2-3") == L23
    assert (
        name("Lumbar Fascia", "Central", "F. TLB Prone L4-5 (3)", "F. TLB Sit. L4-5 (3)")
        == "Lumbar Fascia Central F. TLB L4-5 (3)"
    )
    # pairing by State: the same Pattern, kept whole; whitespace collapsed
    assert name(" pied ", "", "plantar  (3)", "plantar  (3)") == "pied plantar (3)"
    assert name("Abd Dig Min", "Central", "Prone", "Sit.") == "Abd Dig Min Central"
    assert name("", "", "", "") == "unnamed site"


# ---------------------------------------------------------------------------
# store_export
# ---------------------------------------------------------------------------


def test_store_export_stores_every_pair(stored, analysis):
    db, res = stored
    assert (res.added, res.already_stored, res.pairs, res.unpaired) == (4, 0, 4, 0)
    assert res.export_sha256 == hashlib.sha256(EXPORT.read_bytes()).hexdigest()
    assert [(r.muscle, r.side) for r in res.rows] == [
        (L23, "L"),
        (L45, "L"),
        (L23, "R"),
        (L45, "R"),
    ]
    # the session is the reference condition's measurement date
    df = read_device_export(EXPORT)
    ref = df[(df.subject == SUBJECT) & (df.pattern == "F. TLB Prone L2-3")]
    assert ref.measurement_time.min().isoformat() == SESSION
    assert {r.session for r in res.rows} == {SESSION}
    assert res.rows[0].reference == "Relaxed / F. TLB Prone L2-3"
    assert res.rows[0].loaded == "Relaxed / F. TLB Sit. L2-3"
    info = store.store_info(db)
    assert info.counts == {
        "subjects": 1,
        "muscles": 12,
        "sessions": 1,
        "measurements": 0,
        "analyses": 0,
        "device_analyses": 4,
        "device_conditions": 8,
    }
    # every condition, under its own site: the device's quantities
    assert (res.conditions_added, res.conditions_already_stored) == (8, 0)
    c = analysis.conditions.iloc[0]
    first = res.condition_rows[0]
    assert first.muscle == f"Lumbar Fascia Central {c.pattern}" and first.session == SESSION
    with sqlite3.connect(db) as conn:
        (summ,) = conn.execute(
            "SELECT summaries FROM device_conditions WHERE id = ?", (first.condition_id,)
        ).fetchone()
    values = store.conditions.condition_values(summ)
    for q in ("F_hz", "S_n_per_m", "D", "R_ms", "C"):
        key = next(k for k in analysis.device if k[:6] == tuple(c[:6]))
        assert values[q] == analysis.device[key][q]
    assert json.loads(summ)["posterior"]["beta"]["mean"] == c.beta_mean
    check = store.check_store(db)
    assert check.ok and check.unreferenced_files == ()
    assert _files(db) == [f"device_analysis_00000{i}.nc" for i in range(1, 5)]
    with sqlite3.connect(db) as conn:
        conn.row_factory = sqlite3.Row
        rows = conn.execute("SELECT * FROM device_analyses ORDER BY id").fetchall()
    for i, (row, pair) in enumerate(zip(rows, res.rows, strict=True)):
        result = _pair_result(analysis, i)
        p = analysis.pairs.iloc[i]
        assert json.loads(row["summaries"]) == json.loads(json.dumps(result.to_dict()))
        assert (row["model"], row["seed"], row["converged"]) == ("joint", 1, int(p.converged))
        assert (row["export_path"], row["export_sha256"]) == (str(EXPORT), res.export_sha256)
        assert (row["reference_pattern"], row["loaded_pattern"]) == (
            p.reference_pattern,
            p.loaded_pattern,
        )
        assert (row["n_taps_reference"], row["n_taps_loaded"]) == (10, 10)
        assert row["pi_t_device"] == p.Pi_T_device
        assert pair.posterior_path == db.parent / row["posterior_path"]
    # the posterior is the pair's, read back from its netCDF
    loaded = store.load_analysis(db, 1, source=DEVICE)
    assert loaded.summaries["Pi_T"] == _pair_result(analysis).summaries["Pi_T"]
    draws = store.load_draws(db, 1, "Pi_T", source=DEVICE)
    assert summarize(draws).mean == pytest.approx(analysis.pairs.Pi_T_mean[0])
    with pytest.raises(InputError, match=r"analysis 1.*is not in the store"):
        store.load_analysis(db, 1)  # no tap analysis 1


def test_the_same_export_is_not_stored_twice(stored, db_copy, analysis, tmp_path):
    before, files = _dump(db_copy), _files(db_copy)
    again = store.store_export(db_copy, analysis, source=EXPORT, seed=1)
    assert (again.added, again.already_stored, again.pairs) == (0, 4, 4)
    assert [r.analysis_id for r in again.rows] == [r.analysis_id for r in stored[1].rows]
    assert {r.status for r in again.rows} == {"already stored"}
    # the same bytes under another name are the same export
    copy = tmp_path / "renamed_export.csv"
    shutil.copy(EXPORT, copy)
    assert store.store_export(db_copy, analysis, source=copy, seed=1).added == 0
    assert _dump(db_copy) == before and _files(db_copy) == files
    # another seed (or an unseeded run) is another analysis; unseeded runs are one value
    assert store.store_export(db_copy, _first(analysis), source=EXPORT, seed=2).added == 1
    assert store.store_export(db_copy, _first(analysis), source=EXPORT, seed=None).added == 1
    assert (
        store.store_export(db_copy, _first(analysis), source=EXPORT, seed=None).already_stored == 1
    )
    assert store.store_info(db_copy).counts["device_analyses"] == 6
    with sqlite3.connect(db_copy) as conn, pytest.raises(sqlite3.IntegrityError):
        conn.execute(
            "INSERT INTO device_analyses SELECT NULL, subject_id, muscle_id, "
            "session_id, export_sha256, export_path, object, location, "
            "reference_state, reference_pattern, loaded_state, loaded_pattern, "
            "n_taps_reference, n_taps_loaded, model, seed, package_version, created, "
            "summaries, converged, pi_t_device, 'x.nc', measurement_id, operator, "
            "device_summaries FROM device_analyses WHERE seed IS NULL"
        )
    assert store.store_info(db_copy).counts["device_conditions"] == 8  # not again


def test_a_failure_leaves_the_store_unchanged(db_copy, new_db, analysis, monkeypatch):
    real = store.device._insert_device_analysis
    calls = []

    def third_fails(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:  # two pairs inserted and renamed into place already
            assert sum(f.startswith("device_analysis_") for f in _files(new_db)) == 2
            raise sqlite3.OperationalError("disk I/O error")
        return real(*args, **kwargs)

    before, files = _dump(new_db), _files(new_db)
    monkeypatch.setattr(store.device, "_insert_device_analysis", third_fails)
    with pytest.raises(InputError, match=r"disk I/O error.*nothing was changed"):
        store.store_export(new_db, analysis, source=EXPORT, seed=1)
    assert len(calls) == 3
    assert _dump(new_db) == before and _files(new_db) == files == []
    monkeypatch.undo()

    # a failing netCDF write: nothing stored, no pending file left
    writes = []

    def save_fails(result, path):
        writes.append(path)
        if len(writes) == 2:
            raise OSError(28, "No space left on device")
        return save(result, path)

    save = store.connection.save_state_result
    monkeypatch.setattr(store.connection, "save_state_result", save_fails)
    other = _first(analysis, 2)
    with pytest.raises(OSError, match="No space"):
        store.store_export(new_db, other, source=EXPORT, seed=7)
    assert _dump(new_db) == before and _files(new_db) == []
    monkeypatch.undo()
    # an export that is not the one analysed is refused, naming the condition
    before, files = _dump(db_copy), _files(db_copy)
    lines = EXPORT.read_text().splitlines(keepends=True)
    drop = next(i for i, line in enumerate(lines) if f",{SUBJECT}," in line)
    edited = db_copy.parent / "edited.csv"
    edited.write_text("".join(lines[:drop] + lines[drop + 1 :]))
    with pytest.raises(InputError, match="not the file the analysis read"):
        store.store_export(db_copy, analysis, source=edited, seed=1)
    # an analysis of a table made by hand: the file's conditions are checked
    with pytest.raises(
        InputError,
        match=r"S04 .*F\. TLB .*the file has 9 taps of it, the "
        "analysis 10",
    ):
        store.store_export(db_copy, analysis._replace(source={}), source=edited, seed=1)
    with pytest.raises(InputError, match="not a non-negative integer"):
        store.store_export(db_copy, analysis, source=EXPORT, seed=-1)
    with pytest.raises(InputError, match="no such store"):
        store.store_export(db_copy.parent / "missing.sqlite", analysis, source=EXPORT, seed=1)
    assert _dump(db_copy) == before and _files(db_copy) == files


def test_conditions_without_a_pair_are_stored(new_db, analysis):
    cond = analysis.conditions
    alone = analysis._replace(
        pairs=analysis.pairs.iloc[:0],
        pair_keys=(),
        conditions=cond.assign(paired=[False] + [True] * (len(cond) - 1)),
    )
    res = store.store_export(new_db, alone, source=EXPORT, seed=1)
    assert (res.added, res.already_stored, res.pairs, res.unpaired, res.rows) == (0, 0, 0, 1, ())
    assert res.conditions_added == 8
    assert store.store_info(new_db).counts["device_conditions"] == 8
    assert not store.posteriors_dir(new_db).exists() or _files(new_db) == []


# ---------------------------------------------------------------------------
# history, export, compare
# ---------------------------------------------------------------------------


def test_history_export_and_compare_include_device_rows(db_copy, analysis, tmp_path):
    db = db_copy
    # a tap session of the same muscle, a week later
    rel, ten = _taps(tmp_path / "taps")
    tap = store.add_session(
        db,
        SUBJECT,
        L23,
        "2026-03-26",
        side="L",
        relaxed=rel,
        tensed=ten,
        analyze=lambda r, t, **kw: _pair_result(analysis, 1),
    )
    hist = store.history(db, SUBJECT, L23, side="L")
    later_session = "2026-03-26T00:00:00"
    assert [(r.session, r.source) for r in hist.rows] == [
        (SESSION, DEVICE),
        (later_session, "taps"),
    ]
    dev = hist.rows[0]
    p = analysis.pairs.iloc[0]
    assert dev.Pi_T.mean == p.Pi_T_mean and dev.Pi_d.hdi_high == p.Pi_d_hdi95_high
    assert (dev.analysis_id, dev.model, dev.seed, dev.converged) == (1, "joint", 1, True)
    assert dev.n_taps == {"relaxed": 10, "tensed": 10, "probe": 0}
    assert dev.to_dict()["reference"] == "Relaxed / F. TLB Prone L2-3"
    assert [r.source for r in store.history(db, SUBJECT, L23, side="L", source=DEVICE).rows] == [
        DEVICE
    ]
    assert store.history(db, SUBJECT, L23, side="L", model="shared").rows[0].Pi_T is None
    with pytest.raises(InputError, match="not a source"):
        store.history(db, SUBJECT, L23, side="L", source="myoton")
    assert len(store.plot_history(hist).axes) == 2

    out = store.export_csv(db, tmp_path / "cohort.csv")
    with open(out.path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert out.n_rows == len(rows) == 5 and tuple(rows[0]) == store.STORE_CSV_COLUMNS
    assert [(r["muscle"], r["side"], r["source"]) for r in rows] == [
        (L23, "L", DEVICE),
        (L23, "L", "taps"),
        (L23, "R", DEVICE),
        (L45, "L", DEVICE),
        (L45, "R", DEVICE),
    ]
    first = rows[0]
    assert float(first["Pi_T_mean"]) == p.Pi_T_mean
    assert float(first["Pi_T_device"]) == p.Pi_T_device
    assert first["reference"] == "Relaxed / F. TLB Prone L2-3" and first["n_taps_tensed"] == "10"
    assert first["export_sha256"] == hashlib.sha256(EXPORT.read_bytes()).hexdigest()
    assert (db.parent / first["posterior_path"]).is_file()
    assert rows[1]["analysis_id"] == str(tap.analysis_id) and rows[1]["reference"] == ""

    # a second visit in another export (the same taps dated a week later, 2026-03-26)
    later = tmp_path / "later.csv"
    later.write_text(EXPORT.read_text().replace("19/03/2026", "26/03/2026"))
    res = store.store_export(db, _redated(_first(analysis), "2026-03-26"), source=later, seed=1)
    assert res.added == 1 and res.rows[0].session == later_session
    # the tap analysis is preferred in a session with both; source= chooses
    with pytest.raises(InputError, match="has no analysis of model joint"):
        store.compare_sessions(db, SUBJECT, L23, "2026-03-26", "2026-03-19", side="L")
    cmp_ = store.compare_sessions(
        db, SUBJECT, L23, "2026-03-19", "2026-03-26", side="L", source=DEVICE, quantities=["Pi_T"]
    )
    ids = (cmp_.from_analysis, cmp_.to_analysis)
    assert cmp_.source == DEVICE and ids == (1, res.rows[0].analysis_id)
    c = cmp_.changes["Pi_T"]
    a = store.load_draws(db, 1, "Pi_T", source=DEVICE)
    raw = store.compare_sessions(
        db,
        SUBJECT,
        L23,
        "2026-03-19",
        "2026-03-26",
        side="L",
        source=DEVICE,
        quantities=["Pi_T"],
        calibrate=False,
    )
    assert raw.changes["Pi_T"].p_change == store.change_probability(a, a, 0.1).p_change
    # calibrated: one subject, two sessions: too few to estimate, the published prior
    assert c.calibration["source"] == "prior" and "Sci. Rep." in c.calibration["detail"]
    # the same posterior twice: no evidence either way, the change centred on 0
    assert abs(c.p_increase - c.p_decrease) < 4 * c.mcse_increase
    assert c.change.hdi_low < 0 < c.change.hdi_high and abs(c.change.mean) < 0.1 * c.change.sd
    assert c.change.sd > 2 * raw.changes["Pi_T"].to_summary.sd
    assert c.exceeds_mdc95 is False and c.to_dict()["mdc95"]["mean"] > 0
    d = cmp_.to_dict()
    assert d["source"] == DEVICE and d["loaded"] == "Relaxed / F. TLB Sit. L2-3"
    # the device's F of the reference condition's own site: the same taps a week later
    prone = "Lumbar Fascia Central F. TLB Prone L2-3"
    f = store.compare_sessions(
        db,
        SUBJECT,
        prone,
        "2026-03-19",
        "2026-03-26",
        side="L",
        quantities=["F_hz"],
        threshold=0.0,
    )
    assert f.kind == "condition" and f.changes["F_hz"].change.mean == pytest.approx(0, abs=0.05)
    assert f.changes["F_hz"].calibration["source"] == "prior"  # one subject only
    with pytest.raises(InputError, match=r"no device condition of .*F\. TLB L2-3.*Prone"):
        store.compare_sessions(
            db, SUBJECT, L23, "2026-03-19", "2026-03-26", side="L", quantities=["F_hz"]
        )


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def test_myoton_db_end_to_end(tmp_path, analysis, capsys):
    db = tmp_path / "cli" / "cohort.sqlite"
    argv = [
        "myoton",
        str(EXPORT),
        "--pair-by",
        "pattern",
        "--reference",
        "Prone",
        "--loaded",
        "Sit.",
        "--subject",
        SUBJECT,
        "--seed",
        "1",
        "--db",
        str(db),
    ]
    assert main(argv) == 2  # no store yet: refused before the analysis
    err = capsys.readouterr().err
    assert "no such store" in err and "db init" in err and not db.exists()
    assert main(["db", "init", str(db)]) == 0
    code, out = _run(argv)
    assert code == 0 and "4 pair analysis(es) added, 0 already stored" in out
    assert L23 in out and SESSION in out

    history = [
        "db",
        "history",
        "--db",
        str(db),
        "--subject",
        SUBJECT,
        "--muscle",
        L23,
        "--side",
        "L",
    ]
    code, out = _run(history)
    assert code == 0 and "device export" in out and SESSION in out
    assert "reference Relaxed / F. TLB Prone L2-3 -> loaded Relaxed / F. TLB Sit. L2-3" in out
    code, out = _run([*history, "--json"])
    (row,) = json.loads(out)["sessions"]
    # the command line's analysis (--seed 1, --subject S04) is the module's (rng=1)
    assert row["source"] == DEVICE
    assert row["Pi_T"] == _pair_result(analysis).summaries["Pi_T"].to_dict()
    code, out = _run([*history, "--source", "taps"])
    assert code == 0 and "0 session(s)" in out
    assert _run(["db", "export", "--db", str(db), str(tmp_path / "all.csv")])[1].startswith(
        "wrote 4 analyses"
    )
    assert main(["db", "check", "--db", str(db)]) == 0
