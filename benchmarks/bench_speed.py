r"""Speed and footprint: the toolkit against the careful least-squares fit, in one process.

The yardstick is the fit people run today (``benchmarks/bench_tap.py``,
``careful_fit``): ``scipy.optimize.least_squares`` (Levenberg-Marquardt,
finite-difference Jacobian) of :math:`A e^{-\alpha t}\cos(\omega t + \phi) + c` from 18
starts (decrements 0.3, 0.8, 1.6 x phases 0, 60, ..., 300 degrees) at the spectral
peak. Both sides run on the same taps in the same process, one BLAS thread, so a
ratio is measured in the same minute under the same load. Printed, each with the
date, the machine and the load average:

1. ``taps``: ``--n-taps`` taps at 30 dB (beta ~ U(0.3, 1.6), f ~ U(12, 40) Hz): median
   CPU and wall per tap of ``analyze_tap`` (default, pointwise log-likelihood
   included) and of the careful fit; their ratio (target <= 1).
2. ``state``: ``--n-states`` muscles of 8 relaxed + 8 tensed taps (the bundled
   example's design): ``analyze_state`` (stage 1 of all 16 taps included) against the
   careful fits of the same 16 taps; ratio of CPU time (target <= 1: the state
   posterior in at most 16 careful fits' CPU).
3. ``export``: the bundled device export (``data/myoton_export_anon.csv``, 324
   conditions; ``--export-subjects`` to take fewer) with ``bayesmuscle demo``'s
   pairing: CPU per condition, in careful fits, and the wall time with 1 and 2
   workers.
4. ``batch``: taps per second of ``run_batch`` with 1 and 2 workers on
   ``--batch-muscles`` simulated muscles of 8 + 8 taps (pool start-up included), and
   the careful fit's taps per second on one core for comparison.
5. ``startup``: median wall time of ``bayesmuscle --help`` and ``bayesmuscle taps
   --help`` against ``python -c "import numpy"`` (target <= 3 x).
6. ``size``: bytes of a stored 8 + 8 state analysis (``compare=True``, as the demo)
   and of a stored export pair; the store (SQLite + netCDF) per 100,000 taps from the
   batch's store.

A quick check: ``python benchmarks/bench_speed.py --n-taps 5 --n-states 1
--export-subjects 2 --batch-muscles 2``. The full run: ``nice -n 5 python
benchmarks/bench_speed.py``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from datetime import UTC, datetime  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_batch import simulate_cohort  # noqa: E402
from bench_tap import BETA_RANGE, F_RANGE_HZ, _tap, careful_fit  # noqa: E402

from bayesmuscle.errors import ConvergenceWarning  # noqa: E402
from bayesmuscle.export import analyze_export  # noqa: E402
from bayesmuscle.inference.state import analyze_state, save_state_result  # noqa: E402
from bayesmuscle.inference.tap import analyze_tap  # noqa: E402
from bayesmuscle.model import MuscleState  # noqa: E402
from bayesmuscle.simulate import simulate_muscle  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXPORT = ROOT / "data" / "myoton_export_anon.csv"


def machine() -> str:
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()}, {model}, {os.cpu_count()} CPUs"


def stamp() -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"[{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, load {load}]"


def report(name: str, **fields) -> dict:
    out = {"part": name, **fields, "load_average": list(os.getloadavg())}
    print(f"{name} {stamp()}: {json.dumps(fields)}", flush=True)
    return out


def timed(fn, *args, **kwargs):
    c0, t0 = time.process_time(), time.perf_counter()
    value = fn(*args, **kwargs)
    return value, time.process_time() - c0, time.perf_counter() - t0


def part_taps(n: int, seed: int) -> dict:
    gen = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    recs = [
        _tap(float(gen.uniform(*BETA_RANGE)), float(gen.uniform(*F_RANGE_HZ)), 30.0, gen)
        for _ in range(n + 1)
    ]
    analyze_tap(recs[0], rng=0)  # warm-up: imports and caches on both sides
    careful_fit(recs[0])
    tap_cpu, tap_wall, fit_cpu, fit_wall = [], [], [], []
    for i, rec in enumerate(recs[1:]):
        _, c, w = timed(analyze_tap, rec, rng=i)
        tap_cpu.append(c)
        tap_wall.append(w)
        _, c, w = timed(careful_fit, rec)
        fit_cpu.append(c)
        fit_wall.append(w)
    med = statistics.median
    return report(
        "taps",
        n=n,
        fit_cpu_s=med(fit_cpu),
        fit_wall_s=med(fit_wall),
        tap_cpu_s=med(tap_cpu),
        tap_wall_s=med(tap_wall),
        ratio_cpu=med(tap_cpu) / med(fit_cpu),
        ratio_wall=med(tap_wall) / med(fit_wall),
    )


def part_state(n: int, seed: int) -> tuple[dict, float]:
    gen = np.random.default_rng(np.random.SeedSequence([seed, 2]))
    ratios_cpu, ratios_wall, state_cpu, fits_cpu = [], [], [], []
    for i in range(n):
        state = MuscleState(gen.uniform(0.10, 0.26), gen.uniform(0.2, 7.0), gen.uniform(12, 18))
        scan = simulate_muscle(state, k_relaxed=8, k_tensed=8, snr_db=30, rng=gen)
        taps = [*scan.relaxed, *scan.tensed]
        c_fit = w_fit = 0.0
        for rec in taps:
            _, c, w = timed(careful_fit, rec)
            c_fit += c
            w_fit += w
        _, c, w = timed(analyze_state, scan.relaxed, scan.tensed, rng=i)
        ratios_cpu.append(c / c_fit)
        ratios_wall.append(w / w_fit)
        state_cpu.append(c)
        fits_cpu.append(c_fit)
    med = statistics.median
    out = report(
        "state",
        n=n,
        taps_per_state="8+8",
        state_cpu_s=med(state_cpu),
        sixteen_fits_cpu_s=med(fits_cpu),
        ratio_cpu=med(ratios_cpu),
        ratio_wall=med(ratios_wall),
    )
    return out, med(fits_cpu) / 16


def _export(workers: int, subjects: int | None):
    def select(df):
        if subjects is None:
            return df
        keep = sorted(df["subject"].unique())[:subjects]
        return df[df["subject"].isin(keep)]

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    exp, cpu, wall = timed(
        analyze_export,
        EXPORT,
        pair_by="pattern",
        reference="Prone",
        loaded="Sit.",
        select=select,
        workers=workers,
        progress=False,
        rng=0,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu += (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return exp, cpu, wall


def part_export(subjects: int | None, fit_cpu_s: float) -> tuple[dict, object]:
    exp, cpu1, wall1 = _export(1, subjects)
    _, cpu2, wall2 = _export(2, subjects)
    n = len(exp.conditions)
    return report(
        "export",
        conditions=n,
        pairs=len(exp.pairs),
        cpu_s_1_worker=cpu1,
        wall_s_1_worker=wall1,
        cpu_s_2_workers=cpu2,
        wall_s_2_workers=wall2,
        cpu_per_condition_s=cpu1 / n,
        cpu_per_condition_in_careful_fits=cpu1 / n / fit_cpu_s,
    ), exp


def part_batch(muscles: int, seed: int, fit_cpu_s: float, work: Path) -> tuple[dict, Path]:
    from bayesmuscle.batch import run_batch

    manifest = simulate_cohort(work / "cohort", muscles, 8, 30.0, seed)
    n_taps = muscles * 16
    rates = {}
    for workers in (1, 2):
        out = work / f"batch_{workers}"
        db = work / f"store_{workers}.sqlite"
        t0 = time.perf_counter()
        run_batch(manifest, out, workers=workers, db=db, seed=seed, progress=False)
        rates[workers] = n_taps / (time.perf_counter() - t0)
    return report(
        "batch",
        muscles=muscles,
        taps=n_taps,
        taps_per_s_1_worker=rates[1],
        taps_per_s_2_workers=rates[2],
        careful_fit_taps_per_s_1_core=1.0 / fit_cpu_s,
        ratio_1_worker_to_careful_fit=rates[1] * fit_cpu_s,
    ), work / "store_1.sqlite"


def _median_wall(cmd: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def part_startup(repeat: int) -> dict:
    exe = [sys.executable, "-m", "bayesmuscle"]
    numpy_s = _median_wall([sys.executable, "-c", "import numpy"], repeat)
    help_s = _median_wall([*exe, "--help"], repeat)
    taps_s = _median_wall([*exe, "taps", "--help"], repeat)
    return report(
        "startup",
        import_numpy_s=numpy_s,
        help_s=help_s,
        taps_help_s=taps_s,
        ratio_help=help_s / numpy_s,
        ratio_taps_help=taps_s / numpy_s,
    )


def _tree_bytes(paths) -> int:
    total = 0
    for p in paths:
        p = Path(p)
        if p.is_file():
            total += p.stat().st_size
        elif p.is_dir():
            total += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
    return total


def part_size(exp, store: Path | None, muscles: int, work: Path) -> dict:
    gen = np.random.default_rng(5)
    scan = simulate_muscle(MuscleState(0.16, 2.5, 15.0), k_relaxed=8, k_tensed=8, rng=gen)
    res = analyze_state(scan.relaxed, scan.tensed, compare=True, rng=0)
    state_b = save_state_result(res, work / "state.nc").stat().st_size
    pair_sizes = []
    pairs = [v for k, v in exp.results.items() if isinstance(k[0], tuple)]
    for i, r in enumerate(pairs[:20]):
        pair_sizes.append(save_state_result(r, work / f"pair_{i}.nc").stat().st_size)
    fields = {
        "state_8_8_compare_kB": state_b / 1e3,
        "export_pair_kB_median": statistics.median(pair_sizes) / 1e3 if pair_sizes else None,
        "export_pair_kB_max": max(pair_sizes) / 1e3 if pair_sizes else None,
    }
    if store is not None:
        total = _tree_bytes([store, store.with_name(store.stem + "_posteriors")])
        fields["store_bytes_per_tap"] = total / (muscles * 16)
        fields["store_GB_per_100k_taps"] = total / (muscles * 16) * 1e5 / 1e9
    return report("size", **fields)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-taps", type=int, default=30)
    p.add_argument("--n-states", type=int, default=5)
    p.add_argument("--export-subjects", type=int, default=None, help="default: all")
    p.add_argument("--batch-muscles", type=int, default=10)
    p.add_argument("--startup-repeat", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", ConvergenceWarning)
    print(f"bench_speed {stamp()} on {machine()}, Python {platform.python_version()}")
    parts = [part_taps(args.n_taps, args.seed)]
    state, fit_cpu_s = part_state(args.n_states, args.seed)
    parts.append(state)
    export, exp = part_export(args.export_subjects, fit_cpu_s)
    parts.append(export)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        batch, store = part_batch(args.batch_muscles, args.seed, fit_cpu_s, work)
        parts += [batch, part_startup(args.startup_repeat)]
        parts.append(part_size(exp, store, args.batch_muscles, work))
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "parts": parts}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
