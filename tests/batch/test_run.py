"""Cohort batches end to end: executors give the same numbers, resume, failures, store.

Small cohorts (4 analyses x 2 + 2 simulated taps) with a reduced sampler
(:data:`~tests.batch.helpers.FAST`, well under a second per analysis); the numbers
need not be converged, only identical whichever executor ran them."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from bayesmuscle import batch
from bayesmuscle.batch import (
    RESULT_COLUMNS,
    analysis_seed,
    plan_batch,
    read_batch_manifest,
    run_batch,
)
from bayesmuscle.errors import InputError
from bayesmuscle.inference.state import load_state_result
from tests.batch.helpers import FAST, HEADER, SEED, _manifest, table


@pytest.fixture(scope="module")
def reference(cohort, tmp_path_factory):
    """One local worker: the numbers every other executor must reproduce."""
    out = tmp_path_factory.mktemp("ref")
    summary = run_batch(cohort, out, workers=1, seed=SEED, config=FAST, progress=False)
    return summary, out


def test_reference_run(reference):
    summary, out = reference
    counts = (summary.n_analyses, summary.n_done, summary.n_skipped, summary.n_failed)
    assert counts == (4, 4, 0, 0)
    df = pd.read_csv(out / "results.csv")
    assert list(df.columns) == list(RESULT_COLUMNS)
    assert df["error"].isna().all()
    assert (df[["n_taps_relaxed", "n_taps_tensed"]] == 2).all().all()
    assert np.all(df["Pi_d_hdi95_low"] <= df["Pi_d_mean"])
    assert np.all(df["Pi_d_mean"] <= df["Pi_d_hdi95_high"])
    pq = pd.read_parquet(out / "results.parquet")
    assert list(pq.columns) == list(RESULT_COLUMNS)
    np.testing.assert_array_equal(pq["Pi_T_mean"].to_numpy(float), df["Pi_T_mean"].to_numpy())
    # the netCDF is the analysis: its summaries are the table's
    for rec, row in zip(summary.records, df.itertuples(), strict=True):
        res = load_state_result(out / rec["netcdf"])
        assert res.summaries["Pi_T"].mean == row.Pi_T_mean
        assert res.seed == row.seed == rec["seed"]
        assert rec["warnings"]  # FAST is not converged, and the warning is recorded


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_numbers(cohort, reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None
    ) as cluster:
        summary = run_batch(
            cohort,
            tmp_path,
            scheduler=cluster.scheduler_address,
            seed=SEED,
            config=FAST,
            progress=False,
        )
    assert (summary.n_done, summary.n_failed) == (4, 0)
    assert summary.executor.startswith("dask scheduler tcp://")
    pd.testing.assert_frame_equal(table(tmp_path), table(reference[1]), check_exact=True)


def test_rerun_skips_finished_analyses(cohort, reference):
    _, out = reference
    records = sorted((out / "analyses").glob("*.json"))
    stamps = [(p.stat().st_ino, p.stat().st_mtime_ns) for p in records]
    (out / "analyses" / ".left.nc.abc.tmp").write_text("from a killed run")
    summary = run_batch(cohort, out, workers=1, seed=SEED, config=FAST)
    assert (summary.n_done, summary.n_skipped, summary.n_failed) == (0, 4, 0)
    assert [(p.stat().st_ino, p.stat().st_mtime_ns) for p in records] == stamps
    assert not list((out / "analyses").glob(".*.tmp"))
    # another seed is another request: recomputed, not skipped
    tasks = plan_batch(read_batch_manifest(cohort), out, seed=SEED + 1, config=FAST)
    assert not any(batch._reusable(t, batch.read_record(t)) for t in tasks)


def test_two_workers_same_numbers_and_a_failing_analysis_is_recorded(
    cohort, reference, tmp_path, capsys
):
    text = cohort.read_text()
    s9 = tmp_path / "s9"
    s9.mkdir()
    for name in ("relaxed_01.csv", "relaxed_02.csv", "tensed_01.csv"):
        (s9 / name).write_bytes((cohort.parent / "m0" / name).read_bytes())
    bad = s9 / "bad.csv"
    bad.write_text("time_s,acceleration_m_s2\n0,oops\n")
    extra = [
        f"S9,biceps,R,2024-06-01,{name.split('_')[0]},s9/{name}"
        for name in ("relaxed_01.csv", "relaxed_02.csv", "tensed_01.csv")
    ]
    extra.append("S9,biceps,R,2024-06-01,tensed,s9/bad.csv")
    cohort_rows = [
        f"{ln.rsplit(',', 1)[0]},{(cohort.parent / ln.rsplit(',', 1)[1]).as_posix()}"
        for ln in text.splitlines()[1:]
    ]
    # the failing analysis first: order and manifest composition do not change seeds
    manifest = tmp_path / "MANIFEST.csv"
    manifest.write_text("\n".join([HEADER, *extra, *cohort_rows]) + "\n")
    out = tmp_path / "out"
    summary = run_batch(manifest, out, workers=2, seed=SEED, config=FAST, progress=True)
    assert (summary.n_analyses, summary.n_done, summary.n_failed) == (5, 4, 1)
    assert summary.executor == "2 local worker processes"
    assert "5/5" in capsys.readouterr().err  # the progress bar's count
    ((name, error),) = summary.failures
    assert name == "S9 biceps R 2024-06-01"
    assert "only 1 usable tap" in error and "bad.csv" in error and "oops" in error
    df = table(out)
    assert df["error"].notna().tolist() == [True, False, False, False, False]
    assert np.isnan(df.loc[0, "Pi_T_mean"]) and pd.isna(df.loc[0, "converged"])
    assert "bad.csv" in df.loc[0, "rejected"]
    # the four good analyses: the same numbers as with one worker, in another order
    pd.testing.assert_frame_equal(
        df.iloc[1:].reset_index(drop=True),
        table(reference[1]),
        check_exact=True,
        check_dtype=False,
    )
    record = json.loads(next((out / "analyses").glob("S9_*.json")).read_text())
    assert record["error"] == error and record["unreadable"] == ["s9/bad.csv"]
    assert not list((out / "analyses").glob("S9_*.nc"))
    # failed analyses are retried on a rerun (here: failing again), finished ones skipped
    again = run_batch(manifest, out, workers=1, seed=SEED, config=FAST)
    assert (again.n_done, again.n_skipped, again.n_failed) == (0, 4, 1)


def test_store_receives_every_analysis_and_serves_a_new_results_folder(
    cohort, reference, tmp_path
):
    from bayesmuscle import store

    db = tmp_path / "cohort.sqlite"
    summary = run_batch(cohort, tmp_path / "a", workers=2, seed=SEED, config=FAST, db=db)
    assert (summary.n_done, summary.n_failed) == (4, 0)
    df = table(tmp_path / "a")
    assert df["db_analysis_id"].notna().all() and df["db_error"].isna().all()
    ref = table(reference[1])
    cols = [c for c in ref.columns if not c.startswith("db_")]
    pd.testing.assert_frame_equal(df[cols], ref[cols], check_exact=True)
    assert store.store_info(db).counts["analyses"] == 4
    hist = store.history(db, "S1", "gastrocnemius", side="", model="joint")
    (row,) = hist.rows
    assert row.seed == analysis_seed(SEED, "S1", "gastrocnemius", "", "2024-05-01")
    assert row.Pi_T.mean == df.loc[2, "Pi_T_mean"]
    # a fresh results folder: everything comes from the store, nothing is recomputed
    again = run_batch(cohort, tmp_path / "b", workers=1, seed=SEED, config=FAST, db=db)
    assert (again.n_done, again.n_skipped, again.n_failed) == (0, 4, 0)
    assert {r["db"]["status"] for r in again.records} == {"taken from the store"}
    pd.testing.assert_frame_equal(table(tmp_path / "b")[cols], ref[cols], check_exact=True)
    assert store.store_info(db).counts["analyses"] == 4


def test_store_needs_timestamp_sessions(tmp_path):
    p = _manifest(tmp_path, f"{HEADER}\nS,m,L,visit 1,relaxed,a.csv\nS,m,L,visit 1,tensed,b.csv\n")
    with pytest.raises(InputError, match="line 2: 'visit 1'"):
        run_batch(p, tmp_path / "out", db=tmp_path / "x.sqlite")
