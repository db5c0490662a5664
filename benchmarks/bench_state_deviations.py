"""Benchmark of the muscle state on taps that deviate from the one-mode model.

Simulated muscles (as in ``bench_state.py``): relaxed f_0 ~ U(12, 18) Hz, Pi_d ~
U(0.10, 0.26), Pi_T ~ U(0.2, 7), 8 + 8 taps, SNR ~ U(20, 40) dB per muscle, tap scatter
3 % in n and 1 % in omega_n. Two sets on the same muscles' parameters:

* ``mixed``: a random mix of deviations per muscle (``Deviations.draw``: each of third
  mode, exact three-element layer, AR(1) noise, creep, one spoiled tap per multiscan
  with probability 1/2, at least one); the truth is the physical Pi_d = d / (2 sqrt(M
  k)) and Pi_T = K_T / k;
* ``clean``: the one-mode model in white noise.

Per set and estimator it prints the median relative error of the posterior mean and the
coverage of the 95 % interval of Pi_T and Pi_d, broken down by deviation (a muscle
counts under every deviation it has), and the wall time per muscle (stage 1 of the 16
taps plus stage 2). Estimators on the same stage-1 estimates:

* ``auto``: the model of ``bayesmuscle state`` (flagged taps left out, the third mode
  used, ``sls`` unless LOO prefers ``joint`` by more than 2);
* ``joint (old)``: the ``joint`` model as before: every tap used, mode 1 only;
* any model named with ``--models``.

Usage::

    python benchmarks/bench_state_deviations.py --muscles 200 --workers 2 --json OUT.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from bayesmuscle.deviations import DEVIATION_KINDS, Deviations  # noqa: E402
from bayesmuscle.inference.state import analyze_state, estimate_tap  # noqa: E402
from bayesmuscle.model import MuscleState  # noqa: E402
from bayesmuscle.simulate import simulate_muscle  # noqa: E402

#: estimator label -> keyword arguments of analyze_state
ESTIMATORS: dict[str, dict] = {
    "auto": {"model": "auto"},
    "joint (old)": {"model": "joint", "exclude_flagged": False, "mode3": False},
}


def simulate(seed: np.random.SeedSequence, mixed: bool):
    """One muscle: its state, deviations (or None), SNR and recordings."""
    gen = np.random.default_rng(seed)
    state = MuscleState(
        Pi_d=gen.uniform(0.10, 0.26), Pi_T=gen.uniform(0.2, 7.0), f0_hz=gen.uniform(12, 18)
    )
    snr = gen.uniform(20, 40)
    dev_gen = np.random.default_rng(gen.integers(2**63))
    sim_gen = np.random.default_rng(gen.integers(2**63))
    dev = Deviations.draw(state, dev_gen) if mixed else None
    scan = simulate_muscle(
        state,
        k_relaxed=8,
        k_tensed=8,
        deviations=dev,
        snr_db=snr,
        cv_n=0.03,
        cv_omega=0.01,
        rng=sim_gen,
    )
    return state, dev, snr, scan


def stage1(args):
    """Simulate one muscle and run stage 1 on its taps (cached)."""
    seed, mixed, cache = args
    path = None
    if cache is not None:
        path = Path(cache) / f"{'mixed' if mixed else 'clean'}_{seed.spawn_key[-1]:04d}.pkl"
        if path.exists():
            return pickle.loads(path.read_bytes())
    state, dev, snr, scan = simulate(seed, mixed)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est_r = [estimate_tap(r) for r in scan.relaxed]
        est_t = [estimate_tap(r) for r in scan.tensed]
    out = {
        "state": state,
        "deviations": dev,
        "snr_db": snr,
        "relaxed": est_r,
        "tensed": est_t,
        "stage1_s": time.perf_counter() - t0,
    }
    if path is not None:
        path.write_bytes(pickle.dumps(out))
    return out


def muscle(args):
    """Stage 1 (or its cache) and every estimator of one muscle."""
    job, estimators, seed = args
    return stage2((stage1(job), estimators, seed))


def stage2(args):
    """Every estimator on one muscle's stage-1 estimates."""
    item, estimators, seed = args
    state = item["state"]
    rows = {}
    for label, kw in estimators.items():
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = analyze_state(item["relaxed"], item["tensed"], rng=seed, **kw)
        s = res.summaries
        rows[label] = {
            "model": res.model,
            "Pi_T_mean": s["Pi_T"].mean,
            "Pi_T_lo": s["Pi_T"].hdi_low,
            "Pi_T_hi": s["Pi_T"].hdi_high,
            "Pi_d_mean": s["Pi_d"].mean,
            "Pi_d_lo": s["Pi_d"].hdi_low,
            "Pi_d_hi": s["Pi_d"].hdi_high,
            "converged": res.converged,
            "n_excluded": len(getattr(res, "excluded", ()) or ()),
            "stage2_s": time.perf_counter() - t0,
        }
    dev = item["deviations"]
    return {
        "Pi_T": state.Pi_T,
        "Pi_d": state.Pi_d,
        "snr_db": item["snr_db"],
        "labels": list(dev.labels) if dev is not None else [],
        "deviations": dev.to_dict() if dev is not None else None,
        "stage1_s": item["stage1_s"],
        "estimators": rows,
    }


def _figures(rows: list[dict], label: str) -> tuple[float, float, float, float, int]:
    pt = np.array([r["Pi_T"] for r in rows])
    pd = np.array([r["Pi_d"] for r in rows])
    e = [r["estimators"][label] for r in rows]
    err_t = 100 * np.median(np.abs(np.array([x["Pi_T_mean"] for x in e]) / pt - 1))
    err_d = 100 * np.median(np.abs(np.array([x["Pi_d_mean"] for x in e]) / pd - 1))
    cov_t = 100 * np.mean([x["Pi_T_lo"] <= t <= x["Pi_T_hi"] for x, t in zip(e, pt, strict=True)])
    cov_d = 100 * np.mean([x["Pi_d_lo"] <= t <= x["Pi_d_hi"] for x, t in zip(e, pd, strict=True)])
    return float(err_t), float(cov_t), float(err_d), float(cov_d), len(rows)


def report(rows: list[dict], set_name: str, labels: list[str]) -> None:
    """Print the figures of one set."""
    print(f"\n== {set_name}: {len(rows)} muscles")
    print("estimator | subset | n | Pi_T err % | Pi_T cov % | Pi_d err % | Pi_d cov % | time s")
    groups = [("all", rows)]
    if set_name == "mixed":
        groups += [(k, [r for r in rows if k in r["labels"]]) for k in DEVIATION_KINDS]
    for label in labels:
        for g, sub in groups:
            if not sub:
                continue
            et, ct, ed, cd, n = _figures(sub, label)
            t = np.median([r["stage1_s"] + r["estimators"][label]["stage2_s"] for r in sub])
            print(f"{label} | {g} | {n} | {et:.2f} | {ct:.1f} | {ed:.2f} | {cd:.1f} | {t:.2f}")
    models: dict[str, int] = {}
    for r in rows:
        m = r["estimators"][labels[0]]["model"]
        models[m] = models.get(m, 0) + 1
    print(f"models chosen by '{labels[0]}': {models}")
    conv = np.mean([x["converged"] for r in rows for x in r["estimators"].values()])
    print(f"converged: {conv:.1%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--muscles", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=2027)
    parser.add_argument("--sets", default="mixed,clean")
    parser.add_argument("--clean-muscles", type=int, help="muscles of the clean set")
    parser.add_argument("--models", default="", help="further models, comma separated")
    parser.add_argument("--cache", help="folder for the stage-1 estimates (reused)")
    parser.add_argument("--json", metavar="OUT", help="write the per-muscle records")
    args = parser.parse_args()
    estimators = dict(ESTIMATORS)
    for m in filter(None, args.models.split(",")):
        estimators[m] = {"model": m}
    if args.cache:
        Path(args.cache).mkdir(parents=True, exist_ok=True)
    print(
        f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}; {platform.machine()}, "
        f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}; "
        f"workers {args.workers}; seed {args.seed}"
    )
    out = {}
    for set_name in args.sets.split(","):
        n = args.clean_muscles if set_name == "clean" and args.clean_muscles else args.muscles
        seeds = np.random.SeedSequence(args.seed).spawn(n)
        jobs1 = [(s, set_name == "mixed", args.cache) for s in seeds]
        t0 = time.perf_counter()
        rows: list[dict] = []
        out[set_name] = rows
        with ProcessPoolExecutor(max(1, args.workers)) as ex:
            jobs2 = [(j, estimators, i) for i, j in enumerate(jobs1)]
            for row in ex.map(muscle, jobs2):
                rows.append(row)
                if args.json:  # written as it goes: a long run keeps what it has
                    Path(args.json).write_text(json.dumps(out, indent=1, default=float))
        report(rows, set_name, list(estimators))
        print(f"wall {time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
