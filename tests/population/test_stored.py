"""Studies from the store: stored conditions and pairs as tables, the subject report."""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from bayesmuscle import store
from bayesmuscle.errors import InputError
from bayesmuscle.export import analyze_export
from bayesmuscle.inference.sampling import Summary
from bayesmuscle.population import population_effects
from bayesmuscle.population.report import fatigue_curve, render_report
from bayesmuscle.population.simulate import simulate_cohort_export
from bayesmuscle.population.stored import stored_conditions, stored_pairs, subject_report

N = 6


@pytest.fixture(scope="module")
def visits(tmp_path_factory):
    """A store of two visits of 6 subjects (device conditions), and the first export."""
    folder = tmp_path_factory.mktemp("stored")
    db = folder / "s.sqlite"
    store.init_store(db)
    paths = []
    for k, day in enumerate(("19/03/2026", "26/03/2026")):
        path = folder / f"v{k}.csv"
        simulate_cohort_export(path, N, date=day, rng=40 + k)
        store.store_export(db, analyze_export(path, fit=False), source=str(path), seed=0)
        paths.append(path)
    return db, paths


def test_stored_conditions_are_the_exports(visits):
    db, paths = visits
    table = stored_conditions(db)
    assert len(table) == 2 * N * 4
    first = analyze_export(paths[0], fit=False).conditions
    got = table[table["date"] == "2026-03-19"].sort_values(["subject", "side", "pattern"])
    want = first.sort_values(["subject", "side", "pattern"])
    assert list(got["side"]) == list(want["side"])  # Left/Right, as the export
    for q in ("F_hz", "S_n_per_m", "D"):
        np.testing.assert_allclose(got[f"{q}_posterior_mean"], want[f"{q}_posterior_mean"])
        np.testing.assert_allclose(got[f"{q}_posterior_sd"], want[f"{q}_posterior_sd"])
    only = stored_conditions(db, subjects=["S02"])
    assert set(only["subject"]) == {"S02"}


def test_storing_an_export_again_counts_once(visits, tmp_path):
    db, paths = visits
    copy = tmp_path / "c.sqlite"
    shutil.copy(db, copy)
    shutil.copytree(f"{db}".replace(".sqlite", "_posteriors"), tmp_path / "c_posteriors")
    store.store_export(copy, analyze_export(paths[0], fit=False), source=str(paths[0]), seed=0)
    assert len(stored_conditions(copy)) == 2 * N * 4


def _insert_pairs(db, pi_t, r_alpha):
    """Pair analyses of the first visit, written directly (no MCMC)."""
    conn = sqlite3.connect(db)
    with conn:
        subjects = dict(conn.execute("SELECT name, id FROM subjects ORDER BY name"))
        for k, (_name, sid) in enumerate(sorted(subjects.items())):
            (sesid,) = conn.execute(
                "SELECT id FROM sessions WHERE subject_id = ? AND timestamp LIKE '2026-03-19%'",
                (sid,),
            ).fetchone()
            cur = conn.execute(
                "INSERT INTO muscles (subject_id, name, side) VALUES (?, ?, 'L')",
                (sid, "Lumbar Fascia Central F. TLB L2-3"),
            )
            summ = {
                "Pi_T": {"mean": pi_t[k], "sd": 0.05, "hdi95": [pi_t[k] - 0.1, pi_t[k] + 0.1]},
                "r_alpha": {"mean": r_alpha[k], "sd": 0.04, "hdi95": [0, 2]},
            }
            conn.execute(
                "INSERT INTO device_analyses (subject_id, muscle_id, session_id, export_sha256, "
                "export_path, object, location, reference_state, reference_pattern, "
                "loaded_state, loaded_pattern, n_taps_reference, n_taps_loaded, model, seed, "
                "package_version, created, summaries, converged, posterior_path) VALUES "
                "(?, ?, ?, ?, 'x.csv', 'Lumbar Fascia', 'Central', 'Relaxed', "
                "'F. TLB Prone L2-3', 'Relaxed', 'F. TLB Sit. L2-3', 8, 8, 'joint', 0, '0', "
                "'2026-03-19', ?, 1, ?)",
                (sid, cur.lastrowid, sesid, "0" * 64, json.dumps(summ), f"p{k}.nc"),
            )
    conn.close()


def test_stored_pairs_feed_the_pair_quantities(visits, tmp_path):
    db, _ = visits
    copy = tmp_path / "p.sqlite"
    shutil.copy(db, copy)
    gen = np.random.default_rng(5)
    pi_t = 1.0 + 0.3 * gen.standard_normal(N)
    r_alpha = 1.2 + 0.1 * gen.standard_normal(N)
    _insert_pairs(copy, pi_t, r_alpha)
    pairs = stored_pairs(copy)
    assert len(pairs) == N
    assert set(pairs["side"]) == {"Left"}
    eff = population_effects(
        stored_conditions(copy),
        reference="Prone",
        loaded="Sit.",
        pair_by="pattern",
        pairs=pairs,
        quantities=["F_hz", "Pi_T", "r_alpha"],
        rng=0,
    )
    by = {(r.keys["side"], r.quantity): r for r in eff.rows}
    assert by[("Left", "Pi_T")].classical.mean == pytest.approx(pi_t.mean())
    assert by[("Left", "r_alpha")].classical.mean == pytest.approx(r_alpha.mean() - 1.0)
    # the pair rows are keyed like the conditions' rows (the same site pair)
    assert by[("Left", "Pi_T")].keys == by[("Left", "F_hz")].keys
    assert stored_pairs(copy, model="shared").empty


def test_subject_report_from_the_store(visits):
    db, _ = visits
    rep = subject_report(db, "S01", rng=0)
    assert len(rep.sites) == 4
    for site in rep.sites:
        assert set(site.history) == {"F_hz", "S_n_per_m", "D"}
        assert all(len(p) == 2 for p in site.history.values())
        assert {c.quantity for c in site.changes} == {"F_hz", "S_n_per_m", "D"}
        for c in site.changes:
            assert c.mdc95 is not None and c.mdc95 > 0
            assert c.from_session.startswith("2026-03-19")
            assert c.to_session.startswith("2026-03-26")
        assert site.device_session.startswith("2026-03-26")
        assert site.device["F_hz"].posterior is not None
        assert any("MDC95 of F_hz" in n for n in site.notes)
    assert "since 19 March 2026" in render_report(rep)
    again = subject_report(db, "S01", rng=0)
    assert [c.change for s in again.sites for c in s.changes] == [
        c.change for s in rep.sites for c in s.changes
    ]


def test_subject_report_errors(visits):
    db, _ = visits
    with pytest.raises(InputError, match="S01"):
        subject_report(db, "S1")
    with pytest.raises(InputError, match="is not a site"):
        subject_report(db, "S01", muscles=["Lumbar Fascia Central F. TLB Prone L2-4"])


def test_fatigue_curve_is_pi_t_max_times_capacity():
    grid = np.linspace(0.0, 600.0, 7)
    gen = np.random.default_rng(0)
    pi_max = 2.0 + 0.1 * gen.standard_normal((1, 400))
    c = np.exp(-grid / 300.0)[None, None, :] * np.ones((1, 400, 1))
    post = xr.Dataset(
        {
            "Pi_T_max": (("chain", "draw"), pi_max),
            "c": (("chain", "draw", "time_grid_s"), c),
        },
        coords={"time_grid_s": grid},
    )
    result = SimpleNamespace(
        idata=SimpleNamespace(posterior=post), summaries={"tau_F_s": Summary(1, 0.1, 0.8, 1.2)}
    )
    series = SimpleNamespace(time_s=[0, 300], mean=[2.0, 0.8], sd=[0.1, 0.1])
    f = fatigue_curve(result, series)
    np.testing.assert_allclose(f.mean, pi_max.mean() * np.exp(-grid / 300.0))
    assert np.all(f.low < f.mean) and np.all(f.mean < f.high)
    # the band of a scaled constant is the scaled band of Pi_T_max
    lo, hi = np.quantile(pi_max, [0.025, 0.975])
    assert f.low[0] == pytest.approx(lo, abs=0.05) and f.high[0] == pytest.approx(hi, abs=0.05)
    assert math.isclose(f.observed_mean[1], 0.8)


def test_a_site_with_one_session_says_so(tmp_path):
    db, path = tmp_path / "one.sqlite", tmp_path / "one.csv"
    store.init_store(db)
    simulate_cohort_export(path, 4, date="19/03/2026", rng=3)
    store.store_export(db, analyze_export(path, fit=False), source=str(path), seed=0)
    rep = subject_report(db, "S02")
    assert len(rep.sites) == 4
    for site in rep.sites:
        assert site.changes == ()
        assert site.notes[0].startswith("One session so far (19 March 2026): F ")
    assert "a change needs a second session" in render_report(rep)
