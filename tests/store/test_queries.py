"""Reading a store back: history, the CSV export, session lookups."""

from __future__ import annotations

import csv

import pytest

from bayesmuscle import store
from bayesmuscle.errors import InputError
from tests.store.helpers import _add, fake_analyze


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
    assert [r.session for r in hist.rows] == [
        "2024-05-01T10:00:00",
        "2024-05-08T00:00:00",
        "2024-05-15T10:00:00",
    ]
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
    frame = hist.to_frame()
    assert list(frame["session"]) == [r.session for r in hist.rows]
    assert frame["Pi_T_mean"].tolist() == [r.Pi_T.mean for r in hist.rows]
    assert frame["Pi_d_hdi95_high"].tolist() == [r.Pi_d.hdi_high for r in hist.rows]
    assert (frame["n_taps_relaxed"] == 3).all() and (frame["side"] == "L").all()
    series = store.history_series(hist)
    assert series.time_s.tolist() == [0.0, 7 * 86400 - 36000, 14 * 86400]
    assert series.mean.tolist() == [r.Pi_T.mean for r in hist.rows]
    fig = store.plot_history(hist)
    assert len(fig.axes) == 2

    res = store.export_csv(db, tmp_path / "out" / "cohort.csv")
    with open(res.path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert res.n_rows == len(rows) == 4
    assert tuple(rows[0]) == store.STORE_CSV_COLUMNS
    assert [(r["side"], r["session"]) for r in rows] == [
        ("L", "2024-05-01T10:00:00"),
        ("L", "2024-05-08T00:00:00"),
        ("L", "2024-05-15T10:00:00"),
        ("R", "2024-05-01T10:00:00"),
    ]
    first = added["2024-05-01T10:00"].summaries
    assert float(rows[0]["Pi_T_mean"]) == first["Pi_T"]["mean"]
    assert float(rows[0]["Pi_d_hdi95_high"]) == first["Pi_d"]["hdi95"][1]
    assert rows[0]["n_taps_relaxed"] == "3" and rows[0]["converged"] == "True"
    assert (db.parent / rows[0]["posterior_path"]).is_file()


def test_session_lookup_by_prefix(db, scans):
    for i, session in enumerate(["2024-05-01T09:00", "2024-05-01T17:00", "2024-05-08T09:00"]):
        _add(db, scans[i], session=session)
    cmp_ = store.compare_sessions(
        db, "S01", "gastrocnemius", "2024-05-01 09:00", "2024-05-08", quantities=["Pi_T"]
    )
    assert (cmp_.from_session, cmp_.to_session) == ("2024-05-01T09:00:00", "2024-05-08T09:00:00")
    frame = cmp_.to_frame()
    change = cmp_.changes["Pi_T"]
    assert list(frame.index) == ["Pi_T"] and frame.loc["Pi_T", "to_session"] == cmp_.to_session
    assert frame.loc["Pi_T", "p_change"] == change.p_change
    assert frame.loc["Pi_T", "ratio_hdi95_low"] == change.ratio.hdi_low
    assert frame.loc["Pi_T", "from_mean"] == change.from_summary.mean
    assert cmp_.summary().equals(frame)
    for a, b, message in [
        ("2024-05-01", "2024-05-08", "matches 2 sessions"),
        ("2024-06", "2024-05-08", "no session of this muscle matches"),
        ("2024-05-08", "2024-05-08T09", "both name session"),
    ]:
        with pytest.raises(InputError, match=message):
            store.compare_sessions(db, "S01", "gastrocnemius", a, b)
    with pytest.raises(InputError, match="did you mean 'gastrocnemius'"):
        store.history(db, "S01", "gastrocnemus")
