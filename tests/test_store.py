"""The SQLite store: schema and migration, dedupe, atomicity, concurrency, history, change.

Store mechanics use a fast stand-in analysis (:func:`fake_analyze`, synthetic draws);
one module fixture runs the real :func:`~bayesmuscle.inference.state.analyze_state`
(3 + 3 simulated taps, a short sampler run) for the end-to-end checks.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import multiprocessing
import shutil
import sqlite3
import warnings

import numpy as np
import pytest
from scipy import optimize, stats

from bayesmuscle import store
from bayesmuscle._version import __version__
from bayesmuscle.errors import InputError
from bayesmuscle.inference.sampling import Diagnostics, arviz, summarize
from bayesmuscle.inference.state import (
    STATE_SAMPLER_CONFIG,
    StateResult,
    TapEstimate,
    save_state_result,
)
from bayesmuscle.model import MuscleState
from bayesmuscle.simulate import save_multiscan, simulate_muscle

#: A short stage-2 run: enough draws for summaries and comparisons, not converged.
SMALL_CONFIG = dataclasses.replace(
    STATE_SAMPLER_CONFIG, n_warmup=20, n_steps=50, max_steps=50, n_keep=800,
    min_draws_per_chain=10, progress=False,
)  # fmt: skip

# --- change-detection tolerances -------------------------------------------
#: |p_hat - p| in units of the reported MCSE (a 4-sigma bound).
Z_MAX = 4.0
#: Replicates of the MCSE calibration and the allowed range of sd(z) (for 200
#: replicates the sd of a unit-normal sample's sd is 0.05; 5 sigma).
N_REPLICATES = 200
Z_SD_RANGE = (0.75, 1.25)
#: Relative error of the ratio's 95 % HDI bounds from 40 000 paired draws (the
#: bounds' MC sd is ~0.3 %; 3 sigma plus ArviZ's discrete HDI).
RTOL_HDI = 0.012
#: Relative error of the ratio's posterior mean from 40 000 draws (sd/mean = 0.14,
#: MC sd 0.07 %; 4 sigma).
RTOL_RATIO_MEAN = 0.003


# ---------------------------------------------------------------------------
# a fast stand-in for analyze_state (module level: picklable for spawn)
# ---------------------------------------------------------------------------

_FAKE_VARS = ("Pi_d", "Pi_T", "Pi_T_decrement", "Pi_T_frequency", "r_alpha",
              "beta_0", "beta", "f_0", "f", "n_0", "n")  # fmt: skip


def fake_analyze(relaxed, tensed, *, model="joint", config=None, rng=None) -> StateResult:
    """Synthetic posterior: Pi_d and Pi_T set by the taps' peak accelerations."""
    az = arviz()
    gen = np.random.default_rng(rng)
    peak_r = float(np.mean([np.max(np.abs(r.acceleration_m_s2)) for r in relaxed]))
    peak_t = float(np.mean([np.max(np.abs(r.acceleration_m_s2)) for r in tensed]))
    loc = dict.fromkeys(_FAKE_VARS, 1.0) | {"Pi_d": 0.1 + 1e-3 * peak_r, "Pi_T": 1e-2 * peak_t}
    post = {k: v * (1 + 0.02 * gen.standard_normal((4, 50))) for k, v in loc.items()}
    diag = Diagnostics(500.0, 500.0, 1.0, 2.0, 50, True)
    idata = az.from_dict(posterior=post)
    idata.posterior.attrs.update({"model": model, "seed": -1 if rng is None else int(rng),
                                  "rejected": "[]",
                                  "diagnostics": json.dumps(diag.to_dict())})  # fmt: skip

    def est(r):
        return TapEstimate(r.source or "tap", np.zeros(2), np.eye(2), 1.0, 15.0)

    summaries = {k: summarize(v) for k, v in post.items()}
    return StateResult(model, idata, summaries, diag, tuple(map(est, relaxed)),
                       tuple(map(est, tensed)), (), None, rng)  # fmt: skip


def failing_analyze(relaxed, tensed, **kwargs) -> StateResult:
    raise RuntimeError("the sampler exploded")


# ---------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------


def _scan(folder, pi_t: float, seed: int, k: int = 3):
    ms = simulate_muscle(MuscleState(0.16, pi_t, 15.0), k_relaxed=k, k_tensed=k, snr_db=35,
                         rng=seed)  # fmt: skip
    paths = save_multiscan(ms, folder)
    return [str(p) for p in paths[:k]], [str(p) for p in paths[k:]]


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Nine simulated sessions of 3 relaxed + 3 tensed taps (index -> (relaxed, tensed))."""
    root = tmp_path_factory.mktemp("scans")
    return {i: _scan(root / f"s{i}", 3.0 + 0.1 * i, 100 + i) for i in range(9)}


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "cohort.sqlite"
    store.init_store(path)
    return path


def _dump(path) -> list[str]:
    with sqlite3.connect(path) as conn:
        return list(conn.iterdump())


def _files(path) -> list[str]:
    return sorted(p.name for p in store.posteriors_dir(path).iterdir())


def _add(db, scan, session="2024-05-01T09:30", **kw):
    rel, ten = scan
    kw.setdefault("analyze", fake_analyze)
    return store.add_session(db, "S01", "gastrocnemius", session, side="L", relaxed=rel,
                             tensed=ten, **kw)  # fmt: skip


# ---------------------------------------------------------------------------
# schema, versions, bad stores
# ---------------------------------------------------------------------------


def test_init_writes_current_schema_in_wal_mode(db):
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == store.SCHEMA_VERSION == 4
        assert conn.execute("PRAGMA application_id").fetchone()[0] == store.APPLICATION_ID
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
    assert {"subjects", "muscles", "sessions", "measurements", "analyses", "analysis_taps",
            "measurements_by_session", "analyses_by_session",
            "device_analyses"} <= names  # fmt: skip
    assert store.posteriors_dir(db).is_dir()
    again = store.init_store(db)
    assert not again.created and again.schema_version == 4
    assert not list(db.parent.glob("*.bak"))


#: The version-1 schema as released (a frozen copy: the store must keep migrating it).
V1_SCHEMA = """
CREATE TABLE subjects (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE
  CHECK (length(name) > 0), created TEXT NOT NULL);
CREATE TABLE muscles (id INTEGER PRIMARY KEY, subject_id INTEGER NOT NULL REFERENCES
  subjects (id), name TEXT NOT NULL CHECK (length(name) > 0), side TEXT NOT NULL DEFAULT ''
  CHECK (side IN ('', 'L', 'R')), UNIQUE (subject_id, name, side));
CREATE TABLE sessions (id INTEGER PRIMARY KEY, subject_id INTEGER NOT NULL REFERENCES
  subjects (id), timestamp TEXT NOT NULL, notes TEXT NOT NULL DEFAULT '',
  UNIQUE (subject_id, timestamp));
CREATE TABLE measurements (id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES
  sessions (id), muscle_id INTEGER NOT NULL REFERENCES muscles (id), state TEXT NOT NULL
  CHECK (state IN ('relaxed', 'tensed', 'probe')), sha256 TEXT NOT NULL UNIQUE
  CHECK (length(sha256) = 64), original_path TEXT NOT NULL, content BLOB NOT NULL,
  added TEXT NOT NULL);
CREATE TABLE analyses (id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES
  sessions (id), muscle_id INTEGER NOT NULL REFERENCES muscles (id), model TEXT NOT NULL,
  seed INTEGER, package_version TEXT NOT NULL, created TEXT NOT NULL, summaries TEXT NOT
  NULL, converged INTEGER NOT NULL CHECK (converged IN (0, 1)), posterior_path TEXT NOT
  NULL UNIQUE);
CREATE TABLE analysis_taps (analysis_id INTEGER NOT NULL REFERENCES analyses (id),
  measurement_id INTEGER NOT NULL REFERENCES measurements (id),
  PRIMARY KEY (analysis_id, measurement_id)) WITHOUT ROWID;
"""


def _normalised(sql: str) -> str:
    return " ".join(sql.replace("(", " ( ").replace(")", " ) ").replace(",", " , ").split())


def test_frozen_v1_schema_is_the_modules(tmp_path):
    """The module's v1 statements create exactly the tables of the frozen copy."""
    frozen = sqlite3.connect(tmp_path / "a.sqlite")
    frozen.executescript(V1_SCHEMA)
    ours = sqlite3.connect(tmp_path / "b.sqlite")
    for statement in store._SCHEMA_V1:
        ours.execute(statement)
    sql = "SELECT name, sql FROM sqlite_master ORDER BY name"
    a = {n: _normalised(s) for n, s in frozen.execute(sql) if s}
    b = {n: _normalised(s) for n, s in ours.execute(sql) if s}
    assert a == b


def test_v1_store_migrates_with_backup(tmp_path, scans):
    path = tmp_path / "old.sqlite"
    rel, ten = scans[0]
    conn = sqlite3.connect(path)
    conn.executescript(V1_SCHEMA)
    conn.execute(f"PRAGMA application_id = {store.APPLICATION_ID}")
    conn.execute("PRAGMA user_version = 1")
    conn.execute("INSERT INTO subjects VALUES (1, 'S01', '2024-01-01T00:00:00+00:00')")
    conn.execute("INSERT INTO muscles VALUES (1, 1, 'gastrocnemius', 'L')")
    conn.execute("INSERT INTO sessions VALUES (1, 1, '2024-05-01T09:30:00', 'v1 notes')")
    taps = []
    for k, (state, f) in enumerate([("relaxed", f) for f in rel] + [("tensed", f) for f in ten]):
        with open(f, "rb") as fh:
            content = fh.read()
        sha = hashlib.sha256(content).hexdigest()
        taps.append((state, sha))
        conn.execute("INSERT INTO measurements VALUES (?, 1, 1, ?, ?, ?, ?, 'then')",
                     (k + 1, state, sha, f, content))  # fmt: skip
    result = fake_analyze(
        [store.read_tap_file(f, "relaxed").recording for f in rel],
        [store.read_tap_file(f, "tensed").recording for f in ten],
        rng=0,
    )
    folder = store.posteriors_dir(path)
    save_state_result(result, folder / "analysis_000001.nc")
    conn.execute("INSERT INTO analyses VALUES (1, 1, 1, 'joint', 0, ?, 'then', ?, 1, ?)",
                 (__version__, json.dumps(result.to_dict()),
                  f"{folder.name}/analysis_000001.nc"))  # fmt: skip
    conn.executemany("INSERT INTO analysis_taps VALUES (1, ?)", [(k + 1,) for k in range(6)])
    conn.commit()
    conn.close()
    before = _dump(path)

    info = store.store_info(path)
    assert info.schema_version == 4 and info.counts["measurements"] == 6
    backup = tmp_path / "old.sqlite.v1.bak"
    assert _dump(backup) == before  # the copy is the v1 store as it was
    with sqlite3.connect(path) as c:
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert {r[0] for r in c.execute("SELECT tap_duration_s FROM measurements")} == {0.015}
        (tap_set,) = c.execute("SELECT tap_set_sha256 FROM analyses").fetchone()
        names = {r[0] for r in c.execute("SELECT name FROM sqlite_master")}
    assert tap_set == store._tap_set_hash(taps)
    assert {"measurements_by_session", "analyses_by_session"} <= names
    # the migrated store works: history, and the v1 analysis is recognised as identical
    hist = store.history(path, "S01", "gastrocnemius")
    assert hist.rows[0].analysis_id == 1 and hist.rows[0].notes == "v1 notes"
    again = _add(path, scans[0])
    assert again.status == "already analysed" and again.analysis_id == 1
    assert sum(again.duplicate_taps.values()) == 6 and sum(again.new_taps.values()) == 0


def test_newer_schema_is_refused(db):
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA user_version = 99")
    before = _dump(db)
    with pytest.raises(InputError, match=r"newer bayesmuscle.*schema v99"):
        store.store_info(db)
    with pytest.raises(InputError, match="newer"):
        store.init_store(db)
    assert _dump(db) == before


def test_files_that_are_not_stores_are_clear_errors(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    cases = [(tmp_path / "missing.sqlite", "no such store"), (tmp_path, "is a directory"),
             (text, "not an SQLite database"), (empty, "empty file"),
             (other, "not a bayesmuscle store")]  # fmt: skip
    for path, message in cases:
        with pytest.raises(InputError, match=message):
            store.history(path, "S01", "gastrocnemius")
    assert not (tmp_path / "missing.sqlite").exists()  # never created by a read
    with pytest.raises(InputError, match="not overwritten"):
        store.init_store(text)
    assert text.read_text() == "hello\n"
    with pytest.raises(InputError, match="not a bayesmuscle store"):
        store.init_store(other)
    assert store.init_store(empty).created  # an empty file is a new database


# ---------------------------------------------------------------------------
# adding: dedupe, partial sessions, atomicity
# ---------------------------------------------------------------------------


def test_same_tap_file_is_not_stored_twice(db, scans, tmp_path):
    first = _add(db, scans[0], notes="baseline")
    assert first.status == "analysed" and first.new_taps == {"relaxed": 3, "tensed": 3,
                                                             "probe": 0}  # fmt: skip
    files, dump = _files(db), _dump(db)
    # the same files again (the timestamp written differently): nothing changes
    again = _add(db, scans[0], session="2024-05-01 09:30:00")
    assert again.status == "already analysed" and again.analysis_id == first.analysis_id
    assert again.duplicate_taps == {"relaxed": 3, "tensed": 3, "probe": 0}
    assert _dump(db) == dump and _files(db) == files
    # a renamed copy of a stored file is recognised by its content
    copy = tmp_path / "copy_of_relaxed.csv"
    shutil.copy(scans[0][0][0], copy)
    res = store.add_session(db, "S01", "gastrocnemius", "2024-05-01T09:30", side="L",
                            relaxed=[copy], analyze=fake_analyze)  # fmt: skip
    assert res.duplicate_taps["relaxed"] == 1 and _dump(db) == dump
    # ... and refused for another session, or under the other state
    with pytest.raises(InputError, match="already stored for S01 gastrocnemius L session"):
        _add(db, scans[0], session="2024-05-08")
    with pytest.raises(InputError, match="already stored as a relaxed tap"):
        store.add_session(db, "S01", "gastrocnemius", "2024-05-01T09:30", side="L",
                          tensed=[copy], analyze=fake_analyze)  # fmt: skip
    assert _dump(db) == dump
    with pytest.raises(InputError, match="given as relaxed"):
        store.add_session(db, "S02", "soleus", "2024-05-01", relaxed=scans[1][0],
                          tensed=scans[1][0], analyze=fake_analyze)  # fmt: skip
    assert _dump(db) == dump
    # a different model or seed is another analysis of the same taps
    other = _add(db, scans[0], seed=1)
    assert other.status == "analysed" and other.analysis_id != first.analysis_id
    assert sum(other.new_taps.values()) == 0


def test_relaxed_only_is_stored_and_analysed_when_tensed_taps_come(db, scans):
    rel, ten = scans[0]
    res = store.add_session(db, "S01", "biceps", "2024-05-01", relaxed=rel,
                            analyze=failing_analyze)  # fmt: skip
    assert res.status == "not analysed" and res.analysis_id is None
    assert "needs at least 2 relaxed and 2 tensed" in res.reason and res.side is None
    assert store.store_info(db).counts["measurements"] == 3
    hist = store.history(db, "S01", "biceps")
    assert hist.rows[0].Pi_T is None and hist.rows[0].n_taps["relaxed"] == 3
    res = store.add_session(db, "S01", "biceps", "2024-05-01T00:00", tensed=ten,
                            analyze=fake_analyze)  # fmt: skip
    assert res.status == "analysed" and res.total_taps == {"relaxed": 3, "tensed": 3,
                                                           "probe": 0}  # fmt: skip
    assert res.summaries["relaxed"]["n_taps"] == 3  # the stored relaxed taps were analysed
    with sqlite3.connect(db) as conn:
        n = conn.execute("SELECT count(*) FROM analysis_taps WHERE analysis_id = ?",
                         (res.analysis_id,)).fetchone()[0]  # fmt: skip
    assert n == 6


def test_failing_analysis_leaves_the_store_as_it_was(db, scans):
    _add(db, scans[0])
    dump, files = _dump(db), _files(db)
    with pytest.raises(RuntimeError, match="exploded"):
        _add(db, scans[1], session="2024-05-08", analyze=failing_analyze)
    assert _dump(db) == dump and _files(db) == files


def test_failure_after_the_rename_removes_the_posterior(db, scans, monkeypatch):
    """A failure inside the transaction, after the netCDF was renamed into place."""
    dump = _dump(db)

    def broken(*args, **kwargs):
        assert any(n.startswith("analysis_") for n in _files(db))  # renamed already
        raise sqlite3.OperationalError("disk I/O error")

    monkeypatch.setattr(store.sessions, "_result", broken)
    with pytest.raises(InputError, match="disk I/O error"):  # no traceback for the user
        _add(db, scans[0])
    assert _dump(db) == dump and _files(db) == []


def test_bad_tap_file_is_named_and_nothing_is_stored(db, scans, tmp_path):
    _add(db, scans[0])
    dump, files = _dump(db), _files(db)
    bad = tmp_path / "tensed_bad.csv"
    bad.write_text("time_s,acceleration_m_s2\n0.0,1.0\n0.001,oops\n")
    rel, ten = scans[1]
    with pytest.raises(InputError, match=r"tensed_bad\.csv line 3"):
        store.add_session(db, "S01", "gastrocnemius", "2024-05-08", side="L", relaxed=rel,
                          tensed=[*ten, bad], analyze=fake_analyze)  # fmt: skip
    for kwargs, message in [({"session": "May 8"}, "not an ISO 8601"),
                            ({"side": "up"}, "not a side"), ({"model": "best"}, "not a model"),
                            ({"seed": -1}, "non-negative")]:  # fmt: skip
        args = {"session": "2024-05-08", "side": "L"} | kwargs
        with pytest.raises(InputError, match=message):
            store.add_session(db, "S01", "gastrocnemius", args.pop("session"), relaxed=rel,
                              tensed=ten, analyze=fake_analyze, **args)  # fmt: skip
    assert _dump(db) == dump and _files(db) == files


# ---------------------------------------------------------------------------
# two processes at once
# ---------------------------------------------------------------------------


def test_taps_added_during_the_analysis_are_analysed_too(db, scans):
    """Another writer adds taps to the session while this add analyses: it starts again."""
    calls = []

    def analyze(relaxed, tensed, **kwargs):
        calls.append((len(relaxed), len(tensed)))
        if len(calls) == 1:  # meanwhile, another writer stores more tensed taps
            store.add_session(db, "S01", "gastrocnemius", "2024-05-01T09:30", side="L",
                              tensed=scans[1][1], analyze=failing_analyze)  # fmt: skip
        return fake_analyze(relaxed, tensed, **kwargs)

    res = _add(db, scans[0], analyze=analyze)
    assert calls == [(3, 3), (3, 6)]
    assert res.status == "analysed" and res.summaries["tensed"]["n_taps"] == 6
    assert res.new_taps == {"relaxed": 3, "tensed": 3, "probe": 0}
    assert store.store_info(db).counts["analyses"] == 1
    assert store.check_store(db).unreferenced_files == ()


def test_identical_analysis_made_meanwhile_is_not_stored_twice(db, scans):
    calls = []

    def analyze(relaxed, tensed, **kwargs):
        calls.append(1)
        if len(calls) == 1:  # meanwhile, another writer makes the same add
            _add(db, scans[0], analyze=analyze)
        return fake_analyze(relaxed, tensed, **kwargs)

    res = _add(db, scans[0], analyze=analyze)
    assert len(calls) == 2 and res.status == "already analysed"
    assert sum(res.new_taps.values()) == 0 and sum(res.duplicate_taps.values()) == 6
    info = store.store_info(db)
    assert info.counts["analyses"] == 1 and info.counts["measurements"] == 6
    assert len(_files(db)) == 1


def _worker(db, sessions, shared, start) -> None:
    warnings.simplefilter("ignore")
    start.wait(timeout=60)
    for session, scan in [shared, *sessions]:
        store.add_session(db, "S01", "gastrocnemius", session, side="L", relaxed=scan[0],
                          tensed=scan[1], analyze=fake_analyze)  # fmt: skip


def test_two_processes_adding_at_once(db, scans):
    # fork where available (no re-import in the children); spawn elsewhere
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    start = ctx.Event()
    shared = ("2024-06-01T08:00", scans[8])  # both processes add this session
    jobs = [[(f"2024-0{m}-0{d}T{9 + p:02d}:00", scans[4 * p + d - 1]) for d in range(1, 5)]
            for p, m in ((0, 7), (1, 8))]  # fmt: skip
    procs = [ctx.Process(target=_worker, args=(str(db), job, shared, start)) for job in jobs]
    for p in procs:
        p.start()
    start.set()
    for p in procs:
        p.join(timeout=120)
    assert [p.exitcode for p in procs] == [0, 0]
    check = store.check_store(db)
    assert check.ok and check.integrity == "ok" and check.unreferenced_files == ()
    info = store.store_info(db)
    assert info.counts == {"subjects": 1, "muscles": 1, "sessions": 9, "measurements": 54,
                           "analyses": 9, "device_analyses": 0,
                           "device_conditions": 0}  # fmt: skip
    assert len(store.history(db, "S01", "gastrocnemius").rows) == 9


# ---------------------------------------------------------------------------
# history, export, lookups
# ---------------------------------------------------------------------------


def test_history_and_export_contents(db, scans, tmp_path):
    added = {}
    for i, session in [(2, "2024-05-15T10:00"), (0, "2024-05-01T10:00"), (1, "2024-05-08")]:
        added[session] = _add(db, scans[i], session=session)
    store.add_session(
        db,
        "S01",
        "gastrocnemius",
        "2024-05-01T10:00",
        side="R",
        relaxed=scans[3][0],
        tensed=scans[3][1],
        analyze=fake_analyze,
    )
    with pytest.raises(InputError, match="sides L, R"):
        store.history(db, "S01", "gastrocnemius")
    hist = store.history(db, "S01", "gastrocnemius", side="L")
    assert [r.session for r in hist.rows] == ["2024-05-01T10:00:00", "2024-05-08T00:00:00",
                                              "2024-05-15T10:00:00"]  # fmt: skip
    for row in hist.rows:
        want = next(a for a in added.values() if a.session == row.session).summaries
        assert row.Pi_d.to_dict() == want["Pi_d"] and row.Pi_T.to_dict() == want["Pi_T"]
    d = hist.to_dict()
    assert d["side"] == "L" and set(d["sessions"][0]) >= {
        "session",
        "Pi_d",
        "Pi_T",
        "analysis_id",
        "converged",
    }
    series = store.history_series(hist)
    assert series.time_s.tolist() == [0.0, 7 * 86400 - 36000, 14 * 86400]
    assert series.mean.tolist() == [r.Pi_T.mean for r in hist.rows]
    fig = store.plot_history(hist)
    assert len(fig.axes) == 2

    res = store.export_csv(db, tmp_path / "out" / "cohort.csv")
    with open(res.path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert res.n_rows == len(rows) == 4
    assert tuple(rows[0]) == store.EXPORT_COLUMNS
    assert [(r["side"], r["session"]) for r in rows] == [
        ("L", "2024-05-01T10:00:00"), ("L", "2024-05-08T00:00:00"),
        ("L", "2024-05-15T10:00:00"), ("R", "2024-05-01T10:00:00")]  # fmt: skip
    first = added["2024-05-01T10:00"].summaries
    assert float(rows[0]["Pi_T_mean"]) == first["Pi_T"]["mean"]
    assert float(rows[0]["Pi_d_hdi95_high"]) == first["Pi_d"]["hdi95"][1]
    assert rows[0]["n_taps_relaxed"] == "3" and rows[0]["converged"] == "True"
    assert (db.parent / rows[0]["posterior_path"]).is_file()


def test_session_lookup_by_prefix(db, scans):
    for i, session in enumerate(["2024-05-01T09:00", "2024-05-01T17:00", "2024-05-08T09:00"]):
        _add(db, scans[i], session=session)
    cmp_ = store.compare_sessions(db, "S01", "gastrocnemius", "2024-05-01 09:00",
                                  "2024-05-08", quantities=["Pi_T"])  # fmt: skip
    assert (cmp_.from_session, cmp_.to_session) == ("2024-05-01T09:00:00", "2024-05-08T09:00:00")
    for a, b, message in [("2024-05-01", "2024-05-08", "matches 2 sessions"),
                          ("2024-06", "2024-05-08", "no session of this muscle matches"),
                          ("2024-05-08", "2024-05-08T09", "both name session")]:  # fmt: skip
        with pytest.raises(InputError, match=message):
            store.compare_sessions(db, "S01", "gastrocnemius", a, b)
    with pytest.raises(InputError, match="did you mean 'gastrocnemius'"):
        store.history(db, "S01", "gastrocnemus")


# ---------------------------------------------------------------------------
# change detection: oracles
# ---------------------------------------------------------------------------


def _closed_form(mu_a, sd_a, mu_b, sd_b, t):
    """P(B > A(1+t)), P(B < A(1-t)) for independent normals with A > 0 a.s."""
    up = stats.norm.sf(0, mu_b - (1 + t) * mu_a, math.hypot(sd_b, (1 + t) * sd_a))
    down = stats.norm.cdf(0, mu_b - (1 - t) * mu_a, math.hypot(sd_b, (1 - t) * sd_a))
    return up, down


def test_change_probability_matches_closed_form():
    mu_a, sd_a, mu_b, sd_b, t = 3.0, 0.25, 3.4, 0.3, 0.1
    gen = np.random.default_rng(11)
    a, b = gen.normal(mu_a, sd_a, (4, 1000)), gen.normal(mu_b, sd_b, (4, 1000))
    up, down = _closed_form(mu_a, sd_a, mu_b, sd_b, t)
    c = store.change_probability(a, b, t, rng=0)
    for p_hat, mcse, p in [(c.p_increase, c.mcse_increase, up),
                           (c.p_decrease, c.mcse_decrease, down),
                           (c.p_change, c.mcse_change, up + down)]:  # fmt: skip
        assert 0 < mcse < 0.02
        assert abs(p_hat - p) < Z_MAX * mcse
    # the all-pairs estimate equals brute force over every pair
    diff = b.ravel()[None, :] - a.ravel()[:, None]
    brute = np.mean(diff > t * np.abs(a.ravel())[:, None])
    assert c.p_increase == pytest.approx(brute, abs=1e-12)
    assert c.p_change == pytest.approx(c.p_increase + c.p_decrease, abs=1e-12)
    assert (c.n_from, c.n_to, c.threshold) == (4000, 4000, t)


@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_change_mcse_is_calibrated(rho):
    """z = (p_hat - p) / MCSE has sd ~ 1, for independent and for autocorrelated draws."""
    mu_a, sd_a, mu_b, sd_b, t = 1.0, 0.1, 1.12, 0.1, 0.1
    up, _ = _closed_form(mu_a, sd_a, mu_b, sd_b, t)
    gen = np.random.default_rng(5)
    e = gen.standard_normal((N_REPLICATES, 2, 4, 1000))
    x = np.empty_like(e)  # stationary AR(1) chains with unit marginal variance
    x[..., 0] = e[..., 0]
    for k in range(1, e.shape[-1]):
        x[..., k] = rho * x[..., k - 1] + math.sqrt(1 - rho**2) * e[..., k]
    z, naive = [], []
    for xa, xb in x:
        c = store.change_probability(mu_a + sd_a * xa, mu_b + sd_b * xb, t)
        z.append((c.p_increase - up) / c.mcse_increase)
        naive.append((c.p_increase - up) / math.sqrt(up * (1 - up) / xa.size))
    assert Z_SD_RANGE[0] < np.std(z) < Z_SD_RANGE[1]
    assert abs(np.mean(z)) < 4 / math.sqrt(N_REPLICATES)
    if rho > 0:  # a binomial error would be far too small for correlated draws
        assert np.std(naive) > 2.5


def test_ratio_posterior_and_hdi_match_lognormal():
    mu, s = 0.2, math.hypot(0.1, 0.1)  # log B - log A ~ N(mu, s^2)
    gen = np.random.default_rng(3)
    a, b = np.exp(gen.normal(0.0, 0.1, 40_000)), np.exp(gen.normal(mu, 0.1, 40_000))
    c = store.change_probability(a, b, 0.1, rng=1)

    def width(lo):  # the HDI of a lognormal: equal density at both ends, mass 0.95
        hi = math.exp(mu + s * stats.norm.ppf(stats.norm.cdf((math.log(lo) - mu) / s) + 0.95))
        return stats.lognorm.pdf(lo, s, scale=math.exp(mu)) - stats.lognorm.pdf(
            hi, s, scale=math.exp(mu)
        )

    lo_max = math.exp(mu + s * stats.norm.ppf(0.05)) * (1 - 1e-9)
    lo = optimize.brentq(width, math.exp(mu - 5 * s), lo_max)
    hi = math.exp(mu + s * stats.norm.ppf(stats.norm.cdf((math.log(lo) - mu) / s) + 0.95))
    assert c.ratio.hdi_low == pytest.approx(lo, rel=RTOL_HDI)
    assert c.ratio.hdi_high == pytest.approx(hi, rel=RTOL_HDI)
    assert c.ratio.mean == pytest.approx(math.exp(mu + s * s / 2), rel=RTOL_RATIO_MEAN)
    # P(B/A > 1.1) in closed form
    p_up = stats.norm.sf(math.log(1.1), mu, s)
    assert abs(c.p_increase - p_up) < Z_MAX * c.mcse_increase
    # the permutation pairing is reproducible from its seed and only moves the ratio
    again = store.change_probability(a, b, 0.1, rng=1)
    other = store.change_probability(a, b, 0.1, rng=2)
    assert again.ratio == c.ratio and other.ratio != c.ratio
    assert other.p_change == c.p_change


def test_change_probability_bad_input():
    good = np.ones(100)
    for kwargs, message in [({"draws_from": [1.0, np.nan, 2, 3, 4]}, "NaN"),
                            ({"draws_to": [[[1.0]]]}, "shape"),
                            ({"threshold": -0.1}, "relative change"),
                            ({"threshold": float("nan")}, "relative change")]:  # fmt: skip
        args = {"draws_from": good, "draws_to": good, "threshold": 0.1} | kwargs
        with pytest.raises(InputError, match=message):
            store.change_probability(args.pop("draws_from"), args.pop("draws_to"), **args)


# ---------------------------------------------------------------------------
# end to end with the real analysis
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_db(tmp_path_factory, scans):
    """Two sessions of one muscle analysed by the real analyze_state (Pi_T 3.0 -> 3.5)."""
    path = tmp_path_factory.mktemp("real") / "real.sqlite"
    store.init_store(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short run is not converged
        added = [store.add_session(path, "S01", "gastrocnemius", session, side="L",
                                   relaxed=scans[i][0], tensed=scans[i][1], config=SMALL_CONFIG,
                                   seed=i)
                 for i, session in ((0, "2024-05-01"), (5, "2024-05-08"))]  # fmt: skip
    return path, added


def test_real_analysis_is_stored_and_loaded(real_db):
    path, added = real_db
    assert [a.status for a in added] == ["analysed", "analysed"]
    first = added[0]
    result = store.load_analysis(path, first.analysis_id)
    assert result.model == "joint" and len(result.relaxed) == len(result.tensed) == 3
    assert result.summaries["Pi_T"].to_dict() == first.summaries["Pi_T"]
    draws = store.load_draws(path, first.analysis_id, "Pi_T")
    assert draws.ndim == 2 and summarize(draws).mean == pytest.approx(
        first.summaries["Pi_T"]["mean"]
    )
    assert first.summaries["tensed"]["n_taps"] == 3
    assert abs(first.summaries["Pi_T"]["mean"] - 3.0) < 4 * first.summaries["Pi_T"]["sd"]
    with pytest.raises(InputError, match="no posterior variable 'Pi_x'"):
        store.load_draws(path, first.analysis_id, "Pi_x")
    with pytest.raises(InputError, match="analysis 99"):
        store.load_draws(path, 99, "Pi_T")


def test_real_sessions_compared(real_db):
    path, added = real_db
    cmp_ = store.compare_sessions(path, "S01", "gastrocnemius", "2024-05-01", "2024-05-08",
                                  threshold=0.05, calibrate=False, rng=4)  # fmt: skip
    assert (cmp_.from_analysis, cmp_.to_analysis) == tuple(a.analysis_id for a in added)
    c = cmp_.changes["Pi_T"]
    # the same numbers as the pure function on the stored draws
    a = store.load_draws(path, added[0].analysis_id, "Pi_T")
    b = store.load_draws(path, added[1].analysis_id, "Pi_T")
    assert c.p_change == store.change_probability(a, b, 0.05).p_change
    assert c.p_increase > c.p_decrease and 0 <= c.p_change <= 1
    assert c.ratio.mean == pytest.approx(b.mean() / a.mean(), rel=0.05)
    d = cmp_.to_dict()
    assert set(d["quantities"]) == {"Pi_d", "Pi_T"}
    assert d["from"]["session"] == "2024-05-01T00:00:00"
    # a missing posterior file is a clear error, and check_store reports it
    post = added[1].posterior_path
    moved = post.with_suffix(".moved")
    post.rename(moved)
    try:
        with pytest.raises(InputError, match=r"posterior file .* is missing"):
            store.compare_sessions(path, "S01", "gastrocnemius", "2024-05-01", "2024-05-08")
        check = store.check_store(path)
        assert not check.ok and check.missing_posteriors == (
            f"{store.posteriors_dir(path).name}/{post.name}",
        )
    finally:
        moved.rename(post)
