r"""Benchmark of the one-tap posterior: efficiency, calibration and speed.

Simulated single taps: 15 ms tap, 3200 Hz, 0.4 s (1280 samples), f 12-40 Hz, beta
0.3-1.6, offset ~ N(0, 0.2^2) m/s^2.

1. Efficiency: at SNR 20, 30 and 40 dB, ``--n-efficiency`` taps each (beta, f
   uniform on the box); the ratio ``RMSE / RMS(CRB)`` where RMSE is the root mean
   square error of the posterior mean of beta over the taps and RMS(CRB) the root
   mean square of each tap's own Cramér-Rao bound (``bounds.crb_for_recording``);
   the same for the device-style D and for f_hz. Target <= 1.1 (device 2-4).
   Also at the reference point beta = 1, f = 15 Hz (``--n-reference`` taps per
   SNR), where docs/physics.md section 5 quotes the device's 2-4 x CRB.
2. Calibration: ``--n-calibration`` taps with (beta, f) drawn from the prior used
   for inference (``TapPrior(beta=(0.3, 1.6), f_hz=(12, 40))``, log-uniform) and
   SNR uniform on [20, 40] dB; coverage of the central (equal-tailed) 50/90/95 %
   posterior intervals of beta and f_hz (target within 3 points of nominal), and
   the simulation-based-calibration ranks of the truth among 99 posterior draws
   (histogram and ECDF difference saved as PNG).
3. Speed: ``--n-speed`` taps at 30 dB analysed by the default ``analyze_tap``
   (pointwise log-likelihood included), one process, one thread: median wall time
   per tap (target <= 0.5 s) and the bulk ESS of beta (>= 400). In the same run and on
   the same taps, the careful least-squares fit people run today:
   ``scipy.optimize.least_squares`` (method ``"lm"``, finite-difference Jacobian) of
   :math:`A e^{-\alpha t}\cos(\omega t + \phi) + c` from 18 starts (decrements 0.3,
   0.8, 1.6 x phases 0, 60, ..., 300 degrees) at the spectral peak, the best kept.
   Printed: median CPU per tap of both, their ratio (target <= 1), the same for
   ``analyze_tap(pointwise=False)`` and for stage 1 (``estimate_tap``), the fit with
   an analytic Jacobian for reference, and the machine's load average.
4. Misspecified (``--parts misspecified``): ``--n-misspecified`` taps per deviation,
   ``(beta, f)`` from the calibration prior, SNR uniform on [20, 40] dB, offset ~
   N(0, 0.2^2): ``clean``; ``ar1`` (AR(1) noise, rho ~ U(0.3, 0.85)); ``creep``
   (1-5 % of the peak, either sign, time constant 50-300 ms); ``mode3`` (mode 3 at
   Pi_T ~ U(0.5, 7), 3-15 % of mode 1's amplitude); ``layer`` (exact three-element
   layer, B = u / omega_n0, u ~ U(0.05, 0.3)); ``mixed`` (each of the four present
   with probability 1/2, at least one). Coverage of the central 50/90/95 % intervals
   of beta and f_hz of mode 1 (truth: the effective oscillating root,
   ``TapTruth.effective_mode``) by the posterior (``analyze_tap``) and by the stage-1
   Gaussian (``estimate_tap``, intervals in ln beta and ln f), both under the default
   ``TapPrior()`` (the exact layer's effective root may lie outside the box the physical
   mode was drawn from); the models chosen; the
   QC flag rate. Spoiled taps (``spike_burst``, ``probe_jump_off``): the rate at which
   they are flagged, and with which category.

Run ``python benchmarks/bench_tap.py --help``; a quick check:
``python benchmarks/bench_tap.py --n-efficiency 20 --n-calibration 40 --n-speed 5``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402
from scipy.stats import chi2 as chi2_dist  # noqa: E402
from scipy.stats import kstest, norm  # noqa: E402

from bayesmuscle.bounds import crb_for_recording  # noqa: E402
from bayesmuscle.deviations import Spoil  # noqa: E402
from bayesmuscle.device import device_parameters  # noqa: E402
from bayesmuscle.errors import ConvergenceWarning, InputError  # noqa: E402
from bayesmuscle.inference.tap import TapPrior, analyze_tap  # noqa: E402
from bayesmuscle.inference.tap_estimate import estimate_tap  # noqa: E402
from bayesmuscle.model import ModeParameters  # noqa: E402
from bayesmuscle.simulate import simulate_tap  # noqa: E402

BETA_RANGE = (0.3, 1.6)
F_RANGE_HZ = (12.0, 40.0)
OFFSET_SD_M_S2 = 0.2
LEVELS = (0.50, 0.90, 0.95)
N_RANK_DRAWS = 99
FIGURES = Path(__file__).resolve().parent / "figures"
#: The point where docs/physics.md section 5 quotes the device's 2-4 x CRB (beta, f_hz).
REFERENCE = (1.0, 15.0)


def _tap(beta: float, f_hz: float, snr_db: float, gen: np.random.Generator):
    return simulate_tap(
        ModeParameters.from_decrement(beta, f_hz),
        snr_db=snr_db,
        offset_m_s2=float(gen.normal(0.0, OFFSET_SD_M_S2)),
        rng=gen,
    )


def _efficiency_one(task):
    seed, snr_db, fixed = task
    gen = np.random.default_rng(seed)
    beta = float(gen.uniform(*BETA_RANGE))
    f_hz = float(gen.uniform(*F_RANGE_HZ))
    if fixed is not None:
        beta, f_hz = fixed
    rec = _tap(beta, f_hz, snr_db, gen)
    crb = crb_for_recording(rec)
    try:
        dev = device_parameters(rec)
        d, f_dev = dev.D, dev.F_hz
    except InputError:
        d = f_dev = math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = analyze_tap(rec, pointwise=False, rng=gen, warn=False)
    return {
        "beta": rec.truth.beta,
        "f_hz": rec.truth.f_hz,
        "crb_beta": crb.sd_beta,
        "crb_f_hz": crb.sd_f_hz,
        "post_beta": res.beta.mean,
        "post_f_hz": res.f_hz.mean,
        "device_D": d,
        "device_F_hz": f_dev,
        "converged": res.converged,
    }


def _calibration_one(task):
    seed, prior_dict = task
    prior = TapPrior.from_dict(prior_dict)
    gen = np.random.default_rng(seed)
    beta, f_hz = prior.sample(rng=gen)
    snr_db = float(gen.uniform(20.0, 40.0))
    rec = _tap(float(beta), float(f_hz), snr_db, gen)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = analyze_tap(rec, prior=prior, pointwise=False, rng=gen, warn=False)
    post = res.idata.posterior
    out = {"converged": res.converged, "snr_db": snr_db}
    for name, truth in (("beta", rec.truth.beta), ("f_hz", rec.truth.f_hz)):
        draws = np.asarray(post[name]).ravel()
        for level in LEVELS:
            lo, hi = np.quantile(draws, [0.5 - level / 2, 0.5 + level / 2])
            out[f"{name}_in_{level:.2f}"] = bool(lo <= truth <= hi)
        pick = gen.choice(draws.size, N_RANK_DRAWS, replace=False)
        out[f"{name}_rank"] = int(np.sum(draws[pick] < truth))
    return out


def _map(fn, tasks, jobs: int):
    if jobs <= 1:
        return [fn(t) for t in tasks]
    with ProcessPoolExecutor(jobs) as pool:
        return list(pool.map(fn, tasks, chunksize=8))


def _ratio(est, truth, crb) -> float:
    est, truth, crb = (np.asarray(x, dtype=float) for x in (est, truth, crb))
    ok = np.isfinite(est)
    rmse = math.sqrt(np.mean((est[ok] - truth[ok]) ** 2))
    return rmse / math.sqrt(np.mean(crb[ok] ** 2))


def efficiency(
    n: int, snrs: list[float], seed: int, jobs: int, fixed: tuple[float, float] | None = None
) -> dict:
    out = {}
    label = "efficiency" if fixed is None else f"reference beta={fixed[0]:g}, f={fixed[1]:g} Hz"
    for i, snr in enumerate(snrs):
        seeds = np.random.SeedSequence([seed, 1 if fixed is None else 4, i]).generate_state(n)
        rows = _map(_efficiency_one, [(int(s), snr, fixed) for s in seeds], jobs)
        col = {k: [r[k] for r in rows] for k in rows[0]}
        out[f"{snr:g}"] = {
            "n": n,
            "posterior_beta": _ratio(col["post_beta"], col["beta"], col["crb_beta"]),
            "device_D": _ratio(col["device_D"], col["beta"], col["crb_beta"]),
            "posterior_f_hz": _ratio(col["post_f_hz"], col["f_hz"], col["crb_f_hz"]),
            "device_F_hz": _ratio(col["device_F_hz"], col["f_hz"], col["crb_f_hz"]),
            "device_failed": int(np.sum(~np.isfinite(col["device_D"]))),
            "converged": float(np.mean(col["converged"])),
        }
        print(f"{label} {snr:g} dB: {json.dumps(out[f'{snr:g}'])}", flush=True)
    return out


def calibration(n: int, seed: int, jobs: int, figures: Path) -> dict:
    prior = TapPrior(beta=BETA_RANGE, f_hz=F_RANGE_HZ)
    seeds = np.random.SeedSequence([seed, 2]).generate_state(n)
    rows = _map(_calibration_one, [(int(s), prior.to_dict()) for s in seeds], jobs)
    out: dict = {"n": n, "converged": float(np.mean([r["converged"] for r in rows]))}
    ranks = {}
    for name in ("beta", "f_hz"):
        for level in LEVELS:
            out[f"{name}_coverage_{level:.2f}"] = float(
                np.mean([r[f"{name}_in_{level:.2f}"] for r in rows])
            )
        ranks[name] = np.array([r[f"{name}_rank"] for r in rows])
        # chi-square test of uniform ranks in 10 bins
        counts = np.bincount(ranks[name] * 10 // (N_RANK_DRAWS + 1), minlength=10)
        expected = n / 10
        chi2 = float(np.sum((counts - expected) ** 2 / expected))
        out[f"{name}_rank_chi2_p"] = float(chi2_dist.sf(chi2, 9))
        # Kolmogorov-Smirnov on the ranks jittered within their cells (continuous)
        jitter = np.random.default_rng(seed).random(n)
        ks = kstest((ranks[name] + jitter) / (N_RANK_DRAWS + 1), "uniform")
        out[f"{name}_rank_ks_p"] = float(ks.pvalue)
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / "tap_sbc.png"
    _sbc_figure(ranks, n, path)
    out["figure"] = str(path)
    print(f"calibration: {json.dumps(out)}", flush=True)
    return out


def _sbc_figure(ranks: dict, n: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import binom

    fig, axes = plt.subplots(2, 2, figsize=(9, 6), constrained_layout=True)
    n_bins = 20
    n_ranks = N_RANK_DRAWS + 1
    lo, hi = binom.ppf([0.005, 0.995], n, 1 / n_bins)
    u = np.linspace(0, 1, 201)
    band = 1.96 * np.sqrt(u * (1 - u) / n)
    for col, (name, label) in enumerate((("beta", "beta"), ("f_hz", "f [Hz]"))):
        r = ranks[name]
        ax = axes[0, col]
        ax.axhspan(lo, hi, color="C0", alpha=0.2, zorder=0, label="99 % band (uniform)")
        ax.hist(
            r,
            bins=np.linspace(0, n_ranks, n_bins + 1),
            color="0.5",
            alpha=0.7,
            edgecolor="k",
            zorder=1,
        )
        ax.axhline(n / n_bins, color="C0")
        ax.set(title=f"SBC ranks of {label} ({n} taps)", xlabel="rank of truth among 99 draws")
        ax.legend(loc="lower right", fontsize=8)
        ax = axes[1, col]
        ecdf = np.searchsorted(np.sort((r + 0.5) / n_ranks), u, side="right") / r.size
        ax.plot(u, ecdf - u, color="k")
        ax.fill_between(u, -band, band, color="C0", alpha=0.2, label="95 % pointwise band")
        ks = 1.358 / math.sqrt(r.size)  # 95 % simultaneous (Kolmogorov-Smirnov) band
        ax.axhline(ks, color="C3", ls="--", lw=1, label="95 % simultaneous (KS)")
        ax.axhline(-ks, color="C3", ls="--", lw=1)
        ax.axhline(0, color="C0")
        ax.set(
            xlabel="fractional rank", ylabel="ECDF - uniform", title=f"ECDF difference, {label}"
        )
        ax.legend(loc="lower right", fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def careful_fit(rec, jacobian: bool = False):
    """The careful least-squares fit of the damped sinusoid (module docstring, part 3).

    Returns ``(beta, f_hz)`` of the best of the 18 starts.
    """
    t, y = rec.free_oscillation()
    t = t - t[0]
    n_fft = 1 << 16
    spec = np.abs(np.fft.rfft(y - y.mean(), n_fft))
    freqs = np.fft.rfftfreq(n_fft, rec.dt_s)
    band = (freqs >= 6.0) & (freqs <= 60.0)
    f0 = float(freqs[band][np.argmax(spec[band])])
    amp = float(np.max(np.abs(y - y.mean())))

    def resid(p):
        a, alpha, w, ph, c = p
        return a * np.exp(-alpha * t) * np.cos(w * t + ph) + c - y

    def jac(p):
        a, alpha, w, ph, _ = p
        e = np.exp(-alpha * t)
        co, si = np.cos(w * t + ph), np.sin(w * t + ph)
        return np.stack(
            [e * co, -a * t * e * co, -a * t * e * si, -a * e * si, np.ones_like(t)], 1
        )

    best = None
    for beta0 in (0.3, 0.8, 1.6):
        for ph in np.arange(6) * math.pi / 3:
            p0 = [amp, beta0 * f0, 2 * math.pi * f0, ph, float(y.mean())]
            r = least_squares(resid, p0, jac=jac if jacobian else "2-point", method="lm")
            if best is None or r.cost < best.cost:
                best = r
    alpha, w = best.x[1], abs(best.x[2])
    return 2 * math.pi * alpha / w, w / (2 * math.pi)


def speed(n: int, seed: int) -> dict:
    gen = np.random.default_rng(np.random.SeedSequence([seed, 3]))
    recs = [
        _tap(float(gen.uniform(*BETA_RANGE)), float(gen.uniform(*F_RANGE_HZ)), 30.0, gen)
        for _ in range(n + 1)
    ]
    from bayesmuscle.inference.sampling import arviz

    az = arviz()
    analyze_tap(recs[0], rng=0)  # warm-up (imports, caches)
    careful_fit(recs[0])
    times, cpu, cpu_np, cpu_est, cpu_fit, cpu_jac, ess_beta, ess_diag = ([] for _ in range(8))
    methods = []
    load_before = os.getloadavg()[0]
    for i, rec in enumerate(recs[1:]):
        t0, c0 = time.perf_counter(), time.process_time()
        res = analyze_tap(rec, rng=i)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        c0 = time.process_time()
        analyze_tap(rec, rng=i, pointwise=False)
        cpu_np.append(time.process_time() - c0)
        c0 = time.process_time()
        estimate_tap(rec)
        cpu_est.append(time.process_time() - c0)
        c0 = time.process_time()
        careful_fit(rec)
        cpu_fit.append(time.process_time() - c0)
        c0 = time.process_time()
        careful_fit(rec, jacobian=True)
        cpu_jac.append(time.process_time() - c0)
        methods.append(res.method)
        ess_diag.append(res.diagnostics.ess_bulk_min)
        ess_beta.append(float(az.ess(res.idata.posterior["beta"], method="bulk")["beta"]))
    med = {
        k: float(np.median(v))
        for k, v in (
            ("tap", cpu),
            ("tap_np", cpu_np),
            ("est", cpu_est),
            ("fit", cpu_fit),
            ("jac", cpu_jac),
        )
    }
    out = {
        "n": n,
        "n_samples": recs[0].n_samples,
        "median_s": float(np.median(times)),
        "p90_s": float(np.quantile(times, 0.9)),
        "min_s": float(np.min(times)),
        "median_cpu_s": med["tap"],
        "median_cpu_s_no_pointwise": med["tap_np"],
        "median_cpu_s_stage1": med["est"],
        "median_cpu_s_careful_fit": med["fit"],
        "median_cpu_s_careful_fit_analytic_jacobian": med["jac"],
        "ratio_tap_to_fit": med["tap"] / med["fit"],
        "ratio_tap_no_pointwise_to_fit": med["tap_np"] / med["fit"],
        "ratio_stage1_to_fit": med["est"] / med["fit"],
        "ratio_of_medians_per_tap": float(np.median(np.array(cpu) / np.array(cpu_fit))),
        "psis_fraction": float(np.mean([m == "psis" for m in methods])),
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "n_cpus": os.cpu_count(),
        "ess_bulk_min_median": float(np.median(ess_diag)),
        "ess_bulk_min_min": float(np.min(ess_diag)),
        "ess_bulk_beta_stored_median": float(np.median(ess_beta)),
        "ess_bulk_beta_stored_min": float(np.min(ess_beta)),
    }
    print(f"speed: {json.dumps(out)}", flush=True)
    return out


DEVIATIONS = ("clean", "ar1", "creep", "mode3", "layer", "mixed")
SPOILS = ("spike_burst", "probe_jump_off")


def _deviated_tap(kind: str, beta: float, f_hz: float, gen: np.random.Generator):
    mode = ModeParameters.from_decrement(beta, f_hz)
    present = {kind} if kind != "mixed" else set()
    if kind == "mixed":
        while not present:
            present = {d for d in ("ar1", "creep", "mode3", "layer") if gen.random() < 0.5}
    kw: dict = {}
    if "ar1" in present:
        kw["noise_ar1_rho"] = float(gen.uniform(0.3, 0.85))
    if "creep" in present:
        kw["creep_fraction"] = float(gen.choice([-1.0, 1.0]) * gen.uniform(0.01, 0.05))
        kw["creep_time_constant_s"] = float(gen.uniform(0.05, 0.3))
    if "mode3" in present:
        pi_t = float(gen.uniform(0.5, 7.0))
        w3 = mode.omega_n_rad_s * math.sqrt((1 + 9 * pi_t) / (1 + pi_t))
        kw["extra_modes"] = (ModeParameters(w3, mode.alpha_per_s / w3),)
        kw["extra_mode_amplitudes"] = (float(gen.uniform(0.03, 0.15)),)
    if "layer" in present:
        # B relative to the relaxed natural frequency of a muscle whose tensed state
        # this may be: omega_n0 = omega_n / sqrt(1 + Pi_T), Pi_T ~ U(0, 7)
        omega_0 = mode.omega_n_rad_s / math.sqrt(1 + float(gen.uniform(0.0, 7.0)))
        kw["layer_time_constant_s"] = float(gen.uniform(0.05, 0.3)) / omega_0
    if kind in SPOILS:
        kw["spoil"] = Spoil.draw(gen, period_s=1.0 / f_hz, kind=kind)
    return simulate_tap(
        mode,
        snr_db=float(gen.uniform(20.0, 40.0)),
        offset_m_s2=float(gen.normal(0.0, OFFSET_SD_M_S2)),
        rng=gen,
        **kw,
    )


def _misspecified_one(task):
    seed, kind, prior_dict = task
    gen = np.random.default_rng(seed)
    beta, f_hz = TapPrior.from_dict(prior_dict).sample(rng=gen)
    # inference under the default prior: the effective mode of a deviating tap (the
    # exact layer's root) may lie outside the box its physical mode was drawn from
    prior = TapPrior()
    try:
        rec = _deviated_tap(kind, float(beta), float(f_hz), gen)
    except ValueError:  # the exact layer gave no oscillating root
        return None
    truth = {"beta": rec.truth.beta, "f_hz": rec.truth.f_hz}
    c0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        try:
            res = analyze_tap(rec, prior=prior, pointwise=False, rng=gen, warn=False)
            est = estimate_tap(rec, prior)
        except InputError:
            return None
    out = {
        "kind": kind,
        "cpu_s": time.process_time() - c0,
        "model": res.tap_model,
        "flags": list(res.flags),
        "method": res.method,
    }
    post = res.idata.posterior
    for i, name in enumerate(("beta", "f_hz")):
        draws = np.asarray(post[name]).ravel()
        ln_mean = math.log(est.beta) if i == 0 else math.log(est.f_hz)
        # stage 1: Gaussian in (ln beta, ln f); the covariance of (ln n, ln omega_n) maps
        # back through the inverse of the Jacobian of _y_from_beta_f
        sd = _stage1_sd(est, i)
        for level in LEVELS:
            lo, hi = np.quantile(draws, [0.5 - level / 2, 0.5 + level / 2])
            out[f"{name}_in_{level:.2f}"] = bool(lo <= truth[name] <= hi)
            z = norm.ppf(0.5 + level / 2)
            out[f"stage1_{name}_in_{level:.2f}"] = bool(
                abs(math.log(truth[name]) - ln_mean) <= z * sd
            )
    return out


def _stage1_sd(est, index: int) -> float:
    """Sd of ln beta (0) or ln f (1) of a stage-1 estimate (inverse of its Jacobian)."""
    q = (2 * math.pi) ** 2 + est.beta**2
    jac = np.array([[(2 * math.pi) ** 2 / q, 0.0], [est.beta**2 / q, 1.0]])
    inv = np.linalg.inv(jac)
    cov = inv @ est.cov @ inv.T
    return float(math.sqrt(cov[index, index]))


def misspecified(n: int, seed: int, jobs: int) -> dict:
    prior = TapPrior(beta=BETA_RANGE, f_hz=F_RANGE_HZ)
    out: dict = {}
    for k, kind in enumerate((*DEVIATIONS, *SPOILS)):
        seeds = np.random.SeedSequence([seed, 5, k]).generate_state(n)
        rows = [
            r
            for r in _map(
                _misspecified_one, [(int(s), kind, prior.to_dict()) for s in seeds], jobs
            )
            if r
        ]
        entry: dict = {
            "n": len(rows),
            "median_cpu_s": float(np.median([r["cpu_s"] for r in rows])),
        }
        if kind in SPOILS:
            flagged = [r for r in rows if r["flags"]]
            entry["flagged"] = len(flagged) / len(rows)
            cats: dict[str, int] = {}
            for r in rows:
                for f in r["flags"]:
                    cats[f] = cats.get(f, 0) + 1
            entry["flag_counts"] = cats
        else:
            for who in ("", "stage1_"):
                for name in ("beta", "f_hz"):
                    for level in LEVELS:
                        key = f"{who}{name}_in_{level:.2f}"
                        entry[f"{who}{name}_coverage_{level:.2f}"] = float(
                            np.mean([r[key] for r in rows])
                        )
            entry["flagged"] = float(np.mean([bool(r["flags"]) for r in rows]))
            models: dict[str, int] = {}
            for r in rows:
                models[r["model"]] = models.get(r["model"], 0) + 1
            entry["models"] = dict(sorted(models.items(), key=lambda kv: -kv[1])[:6])
            entry["psis_fraction"] = float(np.mean([r["method"] == "psis" for r in rows]))
        out[kind] = entry
        print(f"misspecified {kind}: {json.dumps(entry)}", flush=True)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n-efficiency", type=int, default=300, help="taps per SNR (300)")
    p.add_argument("--snr-db", type=float, nargs="+", default=[20.0, 30.0, 40.0])
    p.add_argument("--n-calibration", type=int, default=1000, help="prior taps (1000)")
    p.add_argument("--n-speed", type=int, default=50, help="timed taps (50)")
    p.add_argument("--n-misspecified", type=int, default=200, help="taps per deviation (200)")
    p.add_argument(
        "--n-reference",
        type=int,
        default=100,
        help="taps per SNR at the reference point beta = 1, f = 15 Hz (100)",
    )
    p.add_argument("--jobs", type=int, default=1, help="processes for parts 1-2 (1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--parts",
        nargs="+",
        default=["efficiency", "reference", "calibration", "speed", "misspecified"],
        choices=["efficiency", "reference", "calibration", "speed", "misspecified"],
    )
    p.add_argument("--figures", type=Path, default=FIGURES, help="folder for the PNG")
    p.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    results: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores"}
    if "efficiency" in args.parts:
        results["efficiency"] = efficiency(args.n_efficiency, args.snr_db, args.seed, args.jobs)
    if "reference" in args.parts:
        results["reference"] = efficiency(
            args.n_reference, args.snr_db, args.seed, args.jobs, fixed=REFERENCE
        )
    if "calibration" in args.parts:
        results["calibration"] = calibration(
            args.n_calibration, args.seed, args.jobs, args.figures
        )
    if "speed" in args.parts:
        results["speed"] = speed(args.n_speed, args.seed)
    if "misspecified" in args.parts:
        results["misspecified"] = misspecified(args.n_misspecified, args.seed, args.jobs)
    results["wall_s"] = time.perf_counter() - t0
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
