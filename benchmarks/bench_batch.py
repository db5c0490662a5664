r"""Benchmark of cohort batches: local processes against a Dask LocalCluster.

Simulates ``--muscles`` muscles (default 200) with ``--taps-per-state`` relaxed and
as many tensed taps each (default 8: 3,200 taps) once into a data folder with its
MANIFEST.csv, then runs the same batch (same seed, default sampler settings) three
times, each into a fresh results folder:

1. ``run_batch(workers=1)``: one local worker process;
2. ``run_batch(workers=2)`` (``--workers``): local worker processes;
3. ``run_batch(scheduler=...)`` on a ``dask.distributed.LocalCluster`` with
   ``--cluster-workers`` single-threaded worker processes (cluster start-up timed
   separately, not in the batch's wall time).

Prints the wall time of each (pool start-up and table writing included), the
speed-up against one worker (target >= 1.8 on 2 idle cores), taps per second, the
per-analysis cost (``elapsed_s`` of the records of run 1, the analysis itself in its
worker), whether the three tables hold identical numbers, and the projected wall
time of ``--project-taps`` taps (default 100,000) on ``--project-cores`` cores
(default 32):

.. math:: T \approx \frac{N_{taps}}{2k} \cdot \frac{\bar c}{P\, e} + T_0,
          \qquad e = \min(1, S_2 / 2)

with :math:`k` taps per state (:math:`N_{taps}/2k` analyses), :math:`\bar c` the
mean per-analysis cost of run 1, :math:`P` the projected cores, :math:`e` the
parallel efficiency measured here (speed-up :math:`S_2` of the 2-worker Dask run
over 1 worker, divided by 2), and :math:`T_0` the fixed overhead of run 1 (its wall
time minus the sum of its analyses). Assumptions: every analysis costs what it does
here (same taps per state, SNR and sampler settings; cluster cores as fast as these
and one single-threaded worker per core), analyses are independent, the scheduler,
the driver and the shared file system keep up (the driver receives about
``P / c`` results per second; per-analysis netCDF size is printed for the storage),
and the efficiency on P cores is the one measured on 2.

The machine must be otherwise idle for the speed-up to mean anything. A quick check
of the script: ``python benchmarks/bench_batch.py --muscles 6``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import date  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from bayesmuscle.batch import BATCH_MANIFEST_COLUMNS, run_batch  # noqa: E402
from bayesmuscle.model import MuscleState  # noqa: E402
from bayesmuscle.simulate import save_multiscan, simulate_muscle  # noqa: E402

#: Muscles simulated: Pi_d, Pi_T and relaxed f0 [Hz] uniform on these ranges.
PI_D_RANGE = (0.10, 0.26)
PI_T_RANGE = (0.2, 7.0)
F0_RANGE_HZ = (12.0, 18.0)


def simulate_cohort(folder: Path, n_muscles: int, taps: int, snr_db: float, seed: int) -> Path:
    """Simulate the cohort (or reuse one already simulated with the same settings)."""
    manifest = folder / "MANIFEST.csv"
    stamp = folder / "cohort.json"
    settings = {"muscles": n_muscles, "taps_per_state": taps, "snr_db": snr_db, "seed": seed}
    if manifest.is_file() and stamp.is_file() and json.loads(stamp.read_text()) == settings:
        return manifest
    gen = np.random.default_rng(seed)
    lines = [",".join(BATCH_MANIFEST_COLUMNS)]
    for i in range(n_muscles):
        state = MuscleState(
            Pi_d=gen.uniform(*PI_D_RANGE),
            Pi_T=gen.uniform(*PI_T_RANGE),
            f0_hz=gen.uniform(*F0_RANGE_HZ),
        )
        scan = simulate_muscle(state, k_relaxed=taps, k_tensed=taps, snr_db=snr_db, rng=gen)
        subject, side = f"S{i // 2 + 1:04d}", "LR"[i % 2]
        for path in save_multiscan(scan, folder / subject / side):
            tap_state = "relaxed" if path.name.startswith("relaxed") else "tensed"
            rel = path.relative_to(folder).as_posix()
            lines.append(f"{subject},gastrocnemius,{side},2024-05-01,{tap_state},{rel}")
    manifest.write_text("\n".join(lines) + "\n")
    stamp.write_text(json.dumps(settings))
    return manifest


def timed_batch(manifest: Path, out: Path, **kwargs) -> tuple[float, object]:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    summary = run_batch(manifest, out, progress=False, **kwargs)
    return time.perf_counter() - t0, summary


def numbers(out: Path):
    import pandas as pd

    df = pd.read_csv(out / "results.csv")
    return df.drop(columns=["elapsed_s"])


def differing_columns(a, b) -> list[str]:
    """Columns whose values differ (NaN equal to NaN)."""
    return [c for c in b.columns if c not in a.columns or not a[c].equals(b[c])]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--muscles", type=int, default=200, help="muscles (default 200)")
    parser.add_argument("--taps-per-state", type=int, default=8, help="taps per state (8)")
    parser.add_argument("--snr", type=float, default=30.0, help="SNR of every tap [dB] (30)")
    parser.add_argument("--seed", type=int, default=0, help="simulation and batch seed (0)")
    parser.add_argument("--workers", type=int, default=2, help="local workers of run 2 (2)")
    parser.add_argument("--cluster-workers", type=int, default=2, help="Dask workers (2)")
    parser.add_argument("--no-dask", action="store_true", help="skip the LocalCluster run")
    parser.add_argument(
        "--data",
        type=Path,
        default=None,
        help="folder for the simulated cohort (kept and reused; default: a "
        "temporary folder, removed)",
    )
    parser.add_argument("--project-taps", type=int, default=100_000, help="(100000)")
    parser.add_argument("--project-cores", type=int, default=32, help="(32)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    if args.muscles < 1 or args.taps_per_state < 2:
        parser.error("need --muscles >= 1 and --taps-per-state >= 2")

    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    data = args.data or tmp / "data"
    data.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        manifest = simulate_cohort(data, args.muscles, args.taps_per_state, args.snr, args.seed)
        t_sim = time.perf_counter() - t0
        n_taps = 2 * args.taps_per_state * args.muscles
        print(
            f"cohort: {args.muscles} muscles, {n_taps} taps at {args.snr:g} dB in {data} "
            f"({t_sim:.1f} s to simulate or reuse)",
            flush=True,
        )
        runs: dict[str, dict] = {}
        t1, s1 = timed_batch(manifest, tmp / "local1", workers=1, seed=args.seed)
        runs["local, 1 worker"] = {"wall_s": t1, "out": tmp / "local1", "summary": s1}
        print(f"local, 1 worker: {t1:.1f} s", flush=True)
        t2, s2 = timed_batch(manifest, tmp / "local2", workers=args.workers, seed=args.seed)
        runs[f"local, {args.workers} workers"] = {
            "wall_s": t2,
            "out": tmp / "local2",
            "summary": s2,
        }
        print(f"local, {args.workers} workers: {t2:.1f} s", flush=True)
        t_cluster = None
        if not args.no_dask:
            from distributed import LocalCluster

            tc = time.perf_counter()
            with LocalCluster(
                n_workers=args.cluster_workers,
                processes=True,
                threads_per_worker=1,
                dashboard_address=None,
            ) as cluster:
                t_cluster = time.perf_counter() - tc
                td, sd = timed_batch(
                    manifest, tmp / "dask", scheduler=cluster.scheduler_address, seed=args.seed
                )
            runs[f"dask LocalCluster, {args.cluster_workers} workers"] = {
                "wall_s": td,
                "out": tmp / "dask",
                "summary": sd,
            }
            print(f"dask LocalCluster: {td:.1f} s (cluster start {t_cluster:.1f} s)", flush=True)

        ref = numbers(tmp / "local1")
        records = s1.records
        costs = [r["elapsed_s"] for r in records if r.get("elapsed_s") is not None]
        c_mean, c_median = statistics.fmean(costs), statistics.median(costs)
        overhead = max(0.0, t1 - sum(costs))
        nc_bytes = statistics.fmean(
            (tmp / "local1" / r["netcdf"]).stat().st_size for r in records if r.get("netcdf")
        )
        figures = {
            "date": date.today().isoformat(),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
            f"{platform.python_implementation()} {platform.python_version()}",
            "muscles": args.muscles,
            "taps": n_taps,
            "snr_db": args.snr,
            "failed": {k: v["summary"].n_failed for k, v in runs.items()},
            "converged_fraction": float(np.mean([bool(r.get("converged")) for r in records])),
            "per_analysis_s": {
                "mean": c_mean,
                "median": c_median,
                "min": min(costs),
                "max": max(costs),
            },
            "netcdf_bytes_per_analysis": nc_bytes,
            "fixed_overhead_1_worker_s": overhead,
            "dask_cluster_start_s": t_cluster,
            "runs": {},
        }
        for name, run in runs.items():
            differ = differing_columns(numbers(run["out"]), ref)
            figures["runs"][name] = {
                "wall_s": run["wall_s"],
                "speedup": t1 / run["wall_s"],
                "taps_per_s": n_taps / run["wall_s"],
                "identical_numbers": not differ,
                "differing_columns": differ,
            }
        par = [v["speedup"] for k, v in figures["runs"].items() if k.startswith("dask")]
        par = par or [figures["runs"][f"local, {args.workers} workers"]["speedup"]]
        cores_measured = args.cluster_workers if not args.no_dask else args.workers
        eff = min(1.0, par[0] / cores_measured)
        n_analyses = args.project_taps / (2 * args.taps_per_state)
        t_proj = n_analyses * c_mean / (args.project_cores * eff) + overhead
        figures["projection"] = {
            "taps": args.project_taps,
            "cores": args.project_cores,
            "analyses": n_analyses,
            "efficiency": eff,
            "wall_s": t_proj,
            "wall_min": t_proj / 60.0,
            "formula": "T = N_taps/(2k) * c_mean / (P * e) + T_0",
            "storage_gb": n_analyses * nc_bytes / 1e9,
        }
        print(f"\n{figures['machine']}; {args.muscles} muscles, {n_taps} taps")
        print(
            f"per analysis ({2 * args.taps_per_state} taps): mean {c_mean:.2f} s, "
            f"median {c_median:.2f} s, range {min(costs):.2f}-{max(costs):.2f} s; "
            f"converged {figures['converged_fraction']:.0%}; netCDF {nc_bytes / 1e3:.0f} kB"
        )
        print("| run | wall [s] | speed-up | taps/s | identical numbers |")
        print("| --- | --- | --- | --- | --- |")
        for name, r in figures["runs"].items():
            print(
                f"| {name} | {r['wall_s']:.1f} | {r['speedup']:.2f} | {r['taps_per_s']:.1f} | "
                f"{'yes' if r['identical_numbers'] else 'NO'} |"
            )
        print(
            f"projection: {args.project_taps} taps = {n_analyses:.0f} analyses on "
            f"{args.project_cores} cores: T = {n_analyses:.0f} x {c_mean:.2f} s / "
            f"({args.project_cores} x {eff:.2f}) + {overhead:.1f} s = {t_proj:.0f} s "
            f"({t_proj / 60:.1f} min); netCDF {figures['projection']['storage_gb']:.1f} GB"
        )
        for name, r in figures["runs"].items():
            if r["differing_columns"]:
                print(f"{name}: numbers differ from 1 worker in {r['differing_columns']}")
        if any(figures["failed"].values()):
            print(f"FAILED analyses: {figures['failed']}")
        if args.json:
            args.json.write_text(json.dumps(figures, indent=2) + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
