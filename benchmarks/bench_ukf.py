"""Benchmark of the unscented Kalman filter: accuracy, tracking, speed.

Usage::

    python benchmarks/bench_ukf.py --accuracy 40 --tracking 20 --naive 6 --speed 20

1. Accuracy: constant-damping taps at 30 dB (f 12-40 Hz, beta 0.3-1.6, 3200 Hz,
   0.4 s, 15 ms tap). The figure of merit is the CRB-normalised RMSE of the final
   smoothed n, ``sqrt(mean_i ((n_hat_i - n_i) / crb_i)^2)`` with ``crb_i`` the
   Cramér–Rao sd of n of tap i (``bounds.crb_for_recording``): 1 for an efficient
   unbiased estimator, target <= 1.5. Also the mean NIS (target [0.8, 1.2]; with
   the fitted noise and, as an independent check, with the true measurement sd) and,
   for comparison, a naive augmented-state filterpy UKF (Euler steps, physical
   state (x, v, zeta, omega_n), hand-set noise) on the first ``--naive`` taps.
2. Tracking: taps with amplitude-dependent damping (``damping_amplitude_coefficient``
   ``kappa`` in [0.3, 1]); fraction of samples where the true ``n(t)``
   (``truth.n_track``) lies in the smoothed 95 % band, over samples where the
   noise-free signal's envelope (running max of |a| over one period) exceeds three
   noise sds. Target >= 90 %.
3. Speed: ms per 1280-sample tap for the forward filter plus the RTS smoother on one
   core (noise given), and separately the noise fit and the default end-to-end call.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.ndimage import maximum_filter1d  # noqa: E402

from bayesmuscle import ukf  # noqa: E402
from bayesmuscle.bounds import crb_for_recording  # noqa: E402
from bayesmuscle.device import device_parameters  # noqa: E402
from bayesmuscle.model import ModeParameters, n_from_beta  # noqa: E402
from bayesmuscle.simulate import simulate_tap  # noqa: E402

SNR_DB = 30.0


def random_mode(rng: np.random.Generator) -> ModeParameters:
    return ModeParameters.from_decrement(rng.uniform(0.3, 1.6), rng.uniform(12.0, 40.0))


def naive_filterpy(rec) -> tuple[float, float]:
    """Plain augmented-state filterpy UKF: Euler steps, hand-set noise. (n_hat, seconds)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    dev = device_parameters(rec)
    dt = rec.dt_s
    k0 = rec.free_start_index
    z = rec.acceleration_m_s2[k0:] - dev.offset_m_s2
    n0 = float(n_from_beta(dev.D))
    w0 = 2 * math.pi * dev.F_peak_hz / math.sqrt(1 - n0 * n0)

    def fx(s, dt):
        x, v, zeta, w = s
        return np.array([x + v * dt, v + (-2 * zeta * w * v - w * w * x) * dt, zeta, w])

    def hx(s):
        x, v, zeta, w = s
        return np.array([-2 * zeta * w * v - w * w * x])

    pts = MerweScaledSigmaPoints(4, alpha=0.1, beta=2.0, kappa=-1.0)
    f = UnscentedKalmanFilter(dim_x=4, dim_z=1, dt=dt, hx=hx, fx=fx, points=pts)
    amp = abs(dev.a1_m_s2) / w0**2
    f.x = np.array([-z[0] / w0**2, 0.0, n0, w0])
    f.P = np.diag([amp**2, (amp * w0) ** 2, (0.3 * n0) ** 2, (0.05 * w0) ** 2])
    f.Q = np.diag([1e-14, 1e-10, 1e-9, 1e-6])
    f.R = np.array([[rec.truth.noise_sd_m_s2**2]])
    t = time.perf_counter()
    try:
        for zk in z:
            f.predict()
            f.update(np.array([zk]))
        n_hat = float(f.x[2])
    except np.linalg.LinAlgError:
        n_hat = math.nan
    return n_hat, time.perf_counter() - t


def accuracy(count: int, n_naive: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    z_ukf, z_naive, nis, nis_true, sd_ratio, div = [], [], [], [], [], 0
    for i in range(count):
        mode = random_mode(rng)
        rec = simulate_tap(mode, snr_db=SNR_DB, rng=rng)
        crb = crb_for_recording(rec)
        res = ukf.filter_tap(rec)
        z_ukf.append((res.n.mean - mode.n) / crb.sd_n)
        sd_ratio.append(res.n.sd / crb.sd_n)
        nis.append(res.nis_mean)
        # the same filter with the true measurement noise: an independent check
        # (with the fitted noise, mean NIS ~ (N - 5) / N by construction of the ML)
        true_noise = dataclasses.replace(res.noise, measurement_sd_m_s2=rec.truth.noise_sd_m_s2)
        nis_true.append(ukf.filter_tap(rec, true_noise).nis_mean)
        div += res.diverged
        if i < n_naive:
            n_hat, _ = naive_filterpy(rec)
            z_naive.append((n_hat - mode.n) / crb.sd_n)
    z_ukf = np.asarray(z_ukf)
    print(f"## accuracy: {count} constant-damping taps, SNR {SNR_DB:.0f} dB (seed {seed})")
    print(f"  CRB-normalised RMSE of n (target <= 1.5): {math.sqrt(np.mean(z_ukf**2)):.3f}")
    print(f"  mean normalised error (bias / CRB):         {np.mean(z_ukf):+.3f}")
    print(f"  max |error| / CRB:                          {np.max(np.abs(z_ukf)):.2f}")
    print(f"  median reported sd / CRB:                   {np.median(sd_ratio):.3f}")
    print(
        f"  mean NIS (target [0.8, 1.2]):               {np.mean(nis):.4f}"
        f"  (per tap {np.min(nis):.3f} .. {np.max(nis):.3f})"
    )
    print(
        f"  mean NIS with the true measurement sd:      {np.mean(nis_true):.4f}"
        f"  (per tap {np.min(nis_true):.3f} .. {np.max(nis_true):.3f})"
    )
    print(f"  diverged: {div}")
    if z_naive:
        zn = np.asarray(z_naive)
        print(
            f"  naive filterpy UKF on the first {zn.size} taps: CRB-normalised RMSE "
            f"{math.sqrt(np.nanmean(zn**2)):.1f} (this filter on the same taps: "
            f"{math.sqrt(np.mean(z_ukf[: zn.size] ** 2)):.2f})"
        )


def tracking(count: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    inside_all, total_all, per_tap, div = 0, 0, [], 0
    for _ in range(count):
        mode = random_mode(rng)
        kappa = rng.uniform(0.3, 1.0)
        rec = simulate_tap(mode, snr_db=SNR_DB, damping_amplitude_coefficient=kappa, rng=rng)
        clean = simulate_tap(mode, damping_amplitude_coefficient=kappa)
        sigma = rec.truth.noise_sd_m_s2
        res = ukf.filter_tap(rec)
        div += res.diverged
        k0 = res.start_index
        true_n = rec.truth.n_track[k0:]
        win = max(1, round(rec.fs_hz / mode.f_hz))
        env = maximum_filter1d(np.abs(clean.acceleration_m_s2), win)[k0:]
        sel = env > 3.0 * sigma
        sm = res.smoothed
        inside = np.abs(true_n - sm.n) <= 1.96 * sm.n_sd
        inside_all += int(np.sum(inside & sel))
        total_all += int(np.sum(sel))
        per_tap.append(float(np.mean(inside[sel])))
    print(
        f"## tracking: {count} taps with amplitude-dependent damping (kappa 0.3-1), "
        f"SNR {SNR_DB:.0f} dB (seed {seed})"
    )
    print(
        f"  true n(t) inside the smoothed 95 % band (target >= 0.90): "
        f"{inside_all / total_all:.3f} of {total_all} samples above 3 noise sd"
    )
    print(
        f"  per tap: min {np.min(per_tap):.3f}, median {np.median(per_tap):.3f}; diverged: {div}"
    )


def speed(count: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    core, cpu, call, fit, full = [], [], [], [], []
    cfg1 = ukf.UKFConfig(passes=1)
    for _ in range(count):
        rec = simulate_tap(random_mode(rng), snr_db=SNR_DB, rng=rng)
        assert rec.n_samples == 1280
        init = ukf.initial_state(rec)
        noise = ukf.UKFNoise(1e-5, 1e-5, rec.truth.noise_sd_m_s2)
        z = rec.acceleration_m_s2[init.start_index :]
        x0, P0 = np.asarray(init.x0), np.asarray(init.P0)
        c0 = time.process_time()
        t0 = time.perf_counter()
        fw = ukf._single_pass(z, x0, P0, noise, rec.dt_s, cfg1)
        ukf._smooth(fw, z.size)
        t1 = time.perf_counter()
        cpu.append(time.process_time() - c0)
        ukf.filter_tap(rec, noise, config=cfg1, initial=init)
        t2 = time.perf_counter()
        ukf.fit_noise(rec, initial=init)
        t3 = time.perf_counter()
        ukf.filter_tap(rec)
        t4 = time.perf_counter()
        core.append(t1 - t0)
        call.append(t2 - t1)
        fit.append(t3 - t2)
        full.append(t4 - t3)
    ms = lambda v: f"median {1e3 * np.median(v):.1f} ms (min {1e3 * np.min(v):.1f})"  # noqa: E731
    print(f"## speed: {count} taps of 1280 samples (1232 filtered), one core")
    print(f"  forward filter + RTS smoother (target <= 40 ms): {ms(core)}")
    print(f"  the same, CPU time (process_time): {ms(cpu)}")
    print(f"  filter_tap with given noise, one pass (incl. device init, tracks): {ms(call)}")
    print(f"  noise fit (fit_noise, grid + L-BFGS-B): {ms(fit)}")
    print(f"  filter_tap default (2 passes, each with a noise fit): {ms(full)}")
    if count:
        rec = simulate_tap(random_mode(rng), snr_db=SNR_DB, rng=rng)
        noise = ukf.UKFNoise(1e-5, 1e-5, rec.truth.noise_sd_m_s2)
        t0 = time.perf_counter()
        ukf.reference_filterpy(rec, noise)
        print(
            f"  plain filterpy UKF + rts_smoother, same model: "
            f"{1e3 * (time.perf_counter() - t0):.0f} ms"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--accuracy", type=int, default=40, help="constant-damping taps")
    ap.add_argument("--naive", type=int, default=6, help="taps for the naive filterpy UKF")
    ap.add_argument("--tracking", type=int, default=20, help="amplitude-dependent taps")
    ap.add_argument("--speed", type=int, default=20, help="taps timed")
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args()
    t = time.perf_counter()
    if args.accuracy:
        accuracy(args.accuracy, args.naive, args.seed)
    if args.tracking:
        tracking(args.tracking, args.seed + 1)
    if args.speed:
        speed(args.speed, args.seed + 2)
    print(f"(total {time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
