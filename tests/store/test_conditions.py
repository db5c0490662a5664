"""Device conditions in the store: myoton --db, history, compare of F/S/D/R/C, reliability."""

from __future__ import annotations

import json

import pytest

from bayesmuscle import store
from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from bayesmuscle.export import analyze_export
from bayesmuscle.reliability.design import ROW_KEYS
from bayesmuscle.reliability.simulate import simulate_study, write_export

MUSCLE = "Gastrocnemius Central Gastrocnemius"
DAYS = ("2026-03-16", "2026-03-23", "2026-03-30")


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """6 subjects x 3 visits of one site, stored with myoton --device-only --db."""
    folder = tmp_path_factory.mktemp("conditions")
    export, db = folder / "retest.csv", folder / "cohort.sqlite"
    write_export(
        simulate_study(6, 3, rng=11, operators=("Anna", "Ben")), export, operator_column=True
    )
    store.init_store(db)
    store.store_export(db, analyze_export(export, fit=False), source=export, seed=None)
    return export, db


def test_myoton_stores_every_condition(filled, tmp_path, capsys):
    export, db = filled[0], tmp_path / "fresh.sqlite"
    assert main(["db", "init", str(db)]) == 0
    capsys.readouterr()
    assert main(["myoton", str(export), "--device-only", "--db", str(db), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["db"]["conditions_added"] == 18 and out["db"]["added"] == 0
    assert {c["session"][:10] for c in out["db"]["conditions"]} == set(DAYS)
    assert {c["muscle"] for c in out["db"]["conditions"]} == {MUSCLE}
    assert len(out["conditions"]) == 18 and out["pairs"] == []
    assert main(["myoton", str(export), "--device-only", "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert "0 condition(s) added, 18 already stored" in text
    assert store.store_info(db).counts["device_conditions"] == 18
    assert main(["myoton", str(export), "--device-only", "--pair-by", "state"]) == 2


def test_history_lists_the_device_quantities(filled, capsys):
    _, db = filled
    hist = store.history(db, "S02", MUSCLE, side="L")
    assert [(r.session[:10], r.kind) for r in hist.rows] == [(d, "condition") for d in DAYS]
    row = hist.rows[0]
    assert set(row.quantities) == {"F_hz", "S_n_per_m", "D", "R_ms", "C"}
    assert row.operator == "Anna" and row.n_taps["relaxed"] == 10
    d = row.to_dict()
    assert d["kind"] == "condition" and set(d["quantities"]["F_hz"]) >= {
        "mean",
        "sd",
        "cv_percent",
        "posterior",
    }
    assert (
        main(
            [
                "db",
                "history",
                "--db",
                str(db),
                "--subject",
                "S02",
                "--muscle",
                MUSCLE,
                "--quantity",
                "D",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "device condition" in text and " D " in text.splitlines()[1]


def test_compare_a_device_quantity(filled, capsys):
    _, db = filled
    argv = [
        "db",
        "compare",
        "--db",
        str(db),
        "--subject",
        "S01",
        "--muscle",
        MUSCLE,
        "--from",
        DAYS[0],
        "--to",
        DAYS[2],
        "--quantity",
        "F_hz",
    ]
    assert main([*argv, "--threshold", "0", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["kind"] == "condition" and res["model"] is None
    c = res["quantities"]["F_hz"]
    assert {"p_change", "p_increase", "p_decrease", "mcse", "ratio", "from", "to"} <= set(c)
    assert c["p_increase"] + c["p_decrease"] == pytest.approx(1.0)
    cal = c["calibration"]
    # the other five subjects' sessions: the site's between-session variance
    assert cal["source"] == "estimated" and cal["n_subjects"] == 5
    assert isinstance(c["exceeds_mdc95"], bool) and c["mdc95"]["mean"] > 0
    # a reliability study's MDC95 instead, and the uncalibrated comparison
    assert main([*argv, "--mdc95", "1.2", "--json"]) == 0
    given = json.loads(capsys.readouterr().out)["quantities"]["F_hz"]["calibration"]
    assert given["source"] == "given" and "MDC95 1.2" in given["detail"]
    assert main([*argv, "--no-calibration", "--json"]) == 0
    raw = json.loads(capsys.readouterr().out)["quantities"]["F_hz"]
    assert "calibration" not in raw
    assert raw["to"]["sd"] < c["true_to"]["sd"]  # within-session uncertainty only
    assert main(argv) == 0
    assert "the site's MDC95" in capsys.readouterr().out
    assert main([*argv[:-1], "Pi_T"]) == 2  # conditions have no analyses
    assert "has no" in capsys.readouterr().err


def test_a_single_subject_gets_the_published_prior(tmp_path):
    export, db = tmp_path / "one.csv", tmp_path / "one.sqlite"
    write_export(simulate_study(1, 2, rng=3), export)
    store.init_store(db)
    store.store_export(db, analyze_export(export, fit=False), source=export, seed=None)
    cmp_ = store.compare_sessions(
        db, "S01", MUSCLE, DAYS[0], DAYS[1], side="L", quantities=["S_n_per_m", "D"], threshold=0.0
    )
    for q in ("S_n_per_m", "D"):
        cal = cmp_.changes[q].calibration
        assert cal["source"] == "prior" and "3-11 %" in cal["detail"]
    with pytest.raises(InputError, match="one MDC95 for several quantities"):
        store.compare_sessions(
            db, "S01", MUSCLE, DAYS[0], DAYS[1], side="L", quantities=["F_hz", "D"], mdc95=1.0
        )


def test_reliability_from_the_store(filled, capsys):
    _, db = filled
    assert (
        main(["reliability", "--db", str(db), "--by", "date", "--parameter", "F_hz", "--json"])
        == 0
    )
    rows = json.loads(capsys.readouterr().out)
    assert [(r["pattern"], r["side"], r["parameter"]) for r in rows] == [(MUSCLE, "L", "F_hz")]
    assert tuple(rows[0]) == ROW_KEYS and rows[0]["n_subjects"] == 6
    s = store.reliability_sessions(db, "multiscan")
    f = s[s["parameter"] == "F_hz"]
    assert set(f["occasion"]) == {1, 2} and f["unit"].nunique() == 18
    assert main(["reliability", "--db", str(db), "--by", "rater", "--parameter", "D"]) == 0
    assert "Gastrocnemius" in capsys.readouterr().out
    with pytest.raises(InputError, match="none of these subjects"):
        store.reliability_sessions(db, "date", subjects=["S99"])


def test_the_command_line_lists_the_device_quantities_of_the_vocabulary():
    from bayesmuscle.cli.db import DEVICE_QUANTITIES as CLI
    from bayesmuscle.reliability.session import DEVICE_QUANTITIES

    assert CLI == DEVICE_QUANTITIES
