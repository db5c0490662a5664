"""Adding sessions: dedupe, partial sessions, atomicity, two processes at once.

Store mechanics use a fast stand-in analysis (:func:`fake_analyze`, synthetic draws)."""

from __future__ import annotations

import multiprocessing
import shutil
import sqlite3
import warnings

import pytest

from bayesmuscle import store
from bayesmuscle.errors import InputError
from bayesmuscle.inference.state import (
    StateResult,
)
from tests.store.helpers import _add, _dump, fake_analyze


def failing_analyze(relaxed, tensed, **kwargs) -> StateResult:
    raise RuntimeError("the sampler exploded")


def _files(path) -> list[str]:
    return sorted(p.name for p in store.posteriors_dir(path).iterdir())


def test_same_tap_file_is_not_stored_twice(db, scans, tmp_path):
    first = _add(db, scans[0], notes="baseline")
    assert first.status == "analysed" and first.new_taps == {"relaxed": 3, "tensed": 3, "probe": 0}
    files, dump = _files(db), _dump(db)
    # the same files again (the timestamp written differently): nothing changes
    again = _add(db, scans[0], session="2024-05-01 09:30:00")
    assert again.status == "already analysed" and again.analysis_id == first.analysis_id
    assert again.duplicate_taps == {"relaxed": 3, "tensed": 3, "probe": 0}
    assert _dump(db) == dump and _files(db) == files
    # a renamed copy of a stored file is recognised by its content
    copy = tmp_path / "copy_of_relaxed.csv"
    shutil.copy(scans[0][0][0], copy)
    res = store.add_session(
        db,
        "S01",
        "gastrocnemius",
        "2024-05-01T09:30",
        side="L",
        relaxed=[copy],
        analyze=fake_analyze,
    )
    assert res.duplicate_taps["relaxed"] == 1 and _dump(db) == dump
    # ... and refused for another session, or under the other state
    with pytest.raises(InputError, match="already stored for S01 gastrocnemius L session"):
        _add(db, scans[0], session="2024-05-08")
    with pytest.raises(InputError, match="already stored as a relaxed tap"):
        store.add_session(
            db,
            "S01",
            "gastrocnemius",
            "2024-05-01T09:30",
            side="L",
            tensed=[copy],
            analyze=fake_analyze,
        )
    assert _dump(db) == dump
    with pytest.raises(InputError, match="given as relaxed"):
        store.add_session(
            db,
            "S02",
            "soleus",
            "2024-05-01",
            relaxed=scans[1][0],
            tensed=scans[1][0],
            analyze=fake_analyze,
        )
    assert _dump(db) == dump
    # a different model or seed is another analysis of the same taps
    other = _add(db, scans[0], seed=1)
    assert other.status == "analysed" and other.analysis_id != first.analysis_id
    assert sum(other.new_taps.values()) == 0


def test_relaxed_only_is_stored_and_analysed_when_tensed_taps_come(db, scans):
    rel, ten = scans[0]
    res = store.add_session(
        db, "S01", "biceps", "2024-05-01", relaxed=rel, analyze=failing_analyze
    )
    assert res.status == "not analysed" and res.analysis_id is None
    assert "needs at least 2 relaxed and 2 tensed" in res.reason and res.side is None
    assert store.store_info(db).counts["measurements"] == 3
    hist = store.history(db, "S01", "biceps")
    assert hist.rows[0].Pi_T is None and hist.rows[0].n_taps["relaxed"] == 3
    res = store.add_session(
        db, "S01", "biceps", "2024-05-01T00:00", tensed=ten, analyze=fake_analyze
    )
    assert res.status == "analysed" and res.total_taps == {"relaxed": 3, "tensed": 3, "probe": 0}
    assert res.summaries["relaxed"]["n_taps"] == 3  # the stored relaxed taps were analysed
    with sqlite3.connect(db) as conn:
        n = conn.execute(
            "SELECT count(*) FROM analysis_taps WHERE analysis_id = ?", (res.analysis_id,)
        ).fetchone()[0]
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
        store.add_session(
            db,
            "S01",
            "gastrocnemius",
            "2024-05-08",
            side="L",
            relaxed=rel,
            tensed=[*ten, bad],
            analyze=fake_analyze,
        )
    for kwargs, message in [
        ({"session": "May 8"}, "not an ISO 8601"),
        ({"side": "up"}, "not a side"),
        ({"model": "best"}, "not a model"),
        ({"seed": -1}, "non-negative"),
    ]:
        args = {"session": "2024-05-08", "side": "L"} | kwargs
        with pytest.raises(InputError, match=message):
            store.add_session(
                db,
                "S01",
                "gastrocnemius",
                args.pop("session"),
                relaxed=rel,
                tensed=ten,
                analyze=fake_analyze,
                **args,
            )
    assert _dump(db) == dump and _files(db) == files


def test_taps_added_during_the_analysis_are_analysed_too(db, scans):
    """Another writer adds taps to the session while this add analyses: it starts again."""
    calls = []

    def analyze(relaxed, tensed, **kwargs):
        calls.append((len(relaxed), len(tensed)))
        if len(calls) == 1:  # meanwhile, another writer stores more tensed taps
            store.add_session(
                db,
                "S01",
                "gastrocnemius",
                "2024-05-01T09:30",
                side="L",
                tensed=scans[1][1],
                analyze=failing_analyze,
            )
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
        store.add_session(
            db,
            "S01",
            "gastrocnemius",
            session,
            side="L",
            relaxed=scan[0],
            tensed=scan[1],
            analyze=fake_analyze,
        )


def test_two_processes_adding_at_once(db, scans):
    # fork where available (no re-import in the children); spawn elsewhere
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    start = ctx.Event()
    shared = ("2024-06-01T08:00", scans[8])  # both processes add this session
    jobs = [
        [(f"2024-0{m}-0{d}T{9 + p:02d}:00", scans[4 * p + d - 1]) for d in range(1, 5)]
        for p, m in ((0, 7), (1, 8))
    ]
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
    assert info.counts == {
        "subjects": 1,
        "muscles": 1,
        "sessions": 9,
        "measurements": 54,
        "analyses": 9,
        "device_analyses": 0,
        "device_conditions": 0,
    }
    assert len(store.history(db, "S01", "gastrocnemius").rows) == 9
