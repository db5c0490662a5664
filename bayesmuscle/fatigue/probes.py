"""Probes recorded as tap files: the MANIFEST.csv and each probe's ``Pi_T`` posterior.

Why a module of its own: a fatigue protocol recorded as taps is a file format
(:func:`read_probe_manifest`, :class:`ProbeManifest`), a simulator that writes it
(:func:`simulate_probe_manifest`) and one muscle-state run per probe
(:func:`probe_posteriors`, giving :class:`ProbePosteriors`). The fatigue fit
(:mod:`~bayesmuscle.fatigue.posterior`) takes the result as its likelihood; it is
joined end to end by :func:`~bayesmuscle.fatigue.posterior.fit_protocol_manifest`.

See :func:`read_probe_manifest` for the ``MANIFEST.csv`` format.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import read_table
from .._random import RNGLike, as_generator
from ..errors import InputError
from ..inference.sampling import Diagnostics, SamplerConfig
from ..recording import (
    DEFAULT_TAP_DURATION_S,
    atomic_write_text,
    parse_float,
    read_tap_csv,
    write_tap_csv,
)
from ..vocabulary import PROBE_MANIFEST_STATES as _PROBE_MANIFEST_STATES
from .capacity import FatigueCurves, simulate_capacity
from .series import ProbeSeries

__all__ = [
    "MANIFEST_COLUMNS",
    "MANIFEST_STATES",
    "PROBE_MANIFEST_COLUMNS",
    "PROBE_MANIFEST_STATES",
    "ProbeManifest",
    "ProbePosteriors",
    "probe_posteriors",
    "read_manifest",
    "read_probe_manifest",
    "simulate_probe_manifest",
]


@dataclass(frozen=True, eq=False)
class ProbePosteriors:
    r"""Per-probe ``Pi_T`` posteriors as one Gaussian in :math:`z = \ln(1 + \Pi_T)`.

    Parameters
    ----------
    series : ProbeSeries
        Probe times, efforts, and each probe's posterior mean and sd of ``Pi_T``
        (for reports, plots and SERIES.csv; the fit uses ``z``).
    log1p_mean : array_like
        Posterior mean of :math:`z_i = \ln(1 + \Pi_{T,i})` per probe.
    log1p_cov : array_like
        Covariance of ``z`` (``N x N``, positive definite): each probe's posterior
        variance on the diagonal, the shared relaxed reference off it
        (:func:`probe_posteriors`).
    rejected : tuple of (str, str), default ()
        Tap files left out, with the reason.
    diagnostics : tuple of Diagnostics, default ()
        The muscle-state runs' diagnostics, one per probe.

    Raises
    ------
    ValueError
        For shapes that do not match or a covariance that is not positive definite.
    """

    series: ProbeSeries
    log1p_mean: NDArray[np.float64]
    log1p_cov: NDArray[np.float64]
    rejected: tuple[tuple[str, str], ...] = ()
    diagnostics: tuple[Diagnostics, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.series, ProbeSeries):
            raise TypeError("series must be a ProbeSeries")
        n = len(self.series)
        mean = np.array(self.log1p_mean, dtype=float).ravel()
        cov = np.array(self.log1p_cov, dtype=float)
        if mean.shape != (n,) or cov.shape != (n, n):
            raise ValueError(f"log1p_mean must have shape ({n},) and log1p_cov ({n}, {n})")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            raise ValueError("log1p_mean and log1p_cov must be finite")
        cov = 0.5 * (cov + cov.T)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise ValueError("log1p_cov must be positive definite") from None
        for arr in (mean, cov):
            arr.setflags(write=False)
        object.__setattr__(self, "log1p_mean", mean)
        object.__setattr__(self, "log1p_cov", cov)
        object.__setattr__(self, "rejected", tuple(tuple(r) for r in self.rejected))
        object.__setattr__(self, "diagnostics", tuple(self.diagnostics))

    def __len__(self) -> int:
        return len(self.series)


# ---------------------------------------------------------------------------
# manifest of tap recordings
# ---------------------------------------------------------------------------

#: Required columns of MANIFEST.csv (any order); ``activation`` is optional.
PROBE_MANIFEST_COLUMNS: tuple[str, ...] = ("time_s", "state", "file")
#: The former name of :data:`PROBE_MANIFEST_COLUMNS` (a batch's manifest has
#: :data:`bayesmuscle.batch.BATCH_MANIFEST_COLUMNS`).
MANIFEST_COLUMNS = PROBE_MANIFEST_COLUMNS
#: Allowed values of the ``state`` column.
PROBE_MANIFEST_STATES: tuple[str, ...] = _PROBE_MANIFEST_STATES
#: The former name of :data:`PROBE_MANIFEST_STATES`.
MANIFEST_STATES = PROBE_MANIFEST_STATES


@dataclass(frozen=True, eq=False)
class ProbeManifest:
    """A fatigue protocol recorded as tap files (from :func:`read_probe_manifest`).

    Parameters
    ----------
    relaxed : tuple of pathlib.Path
        Tap files of the relaxed reference multiscan.
    probe_time_s : array_like
        Time of each probe [s], strictly increasing.
    activation : array_like
        Effort in ``[0, 1]`` from each probe until the next.
    probe_files : tuple of tuple of pathlib.Path
        Tap files of each probe's maximal-effort multiscan.
    source : str
        The manifest's path.
    """

    relaxed: tuple[Path, ...]
    probe_time_s: NDArray[np.float64]
    activation: NDArray[np.float64]
    probe_files: tuple[tuple[Path, ...], ...]
    source: str = "manifest"

    def __post_init__(self) -> None:
        for name in ("probe_time_s", "activation"):
            arr = np.array(getattr(self, name), dtype=float).ravel()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not (self.probe_time_s.size == self.activation.size == len(self.probe_files)):
            raise ValueError("probe_time_s, activation and probe_files must have equal lengths")

    def __len__(self) -> int:
        return len(self.probe_files)


def read_probe_manifest(path: str | os.PathLike[str]) -> ProbeManifest:
    """Read a MANIFEST.csv: a fatigue protocol given as tap recordings at known times.

    Format: comma-separated, header with the columns ``time_s``, ``state``, ``file``
    (any order, case-insensitive) and optionally ``activation``; one row per tap
    file; ``#`` comments and blank lines are ignored.

    * ``state`` is ``relaxed`` or ``probe``. All ``relaxed`` rows form the relaxed
      reference multiscan (at least 2 files; their ``time_s`` is only a record, it
      typically equals the first probe's time). The ``probe`` rows with the same
      ``time_s`` form one maximal-effort probe multiscan at that time (at least 2
      files), which measures ``Pi_T = Pi_T_max c(time_s)``; the first probe is taken
      as fresh (``c = 1``).
    * ``time_s`` [s] never decreases from row to row.
    * ``file`` is a tap CSV (``time_s,acceleration_m_s2``), relative to the
      manifest's folder or absolute; each file at most once.
    * ``activation`` (effort in ``[0, 1]``, 1 a maximal hold, 0 rest) holds from the
      probe's time until the next probe's time, as in SERIES.csv; every row of one
      probe gives the same value, relaxed rows may leave it empty. **Without the
      column every interval is rest** (``activation = 0``): the probes are then the
      only efforts, and the fit reports ``c_inf``, ``tau_F_s`` and ``tau_R_s`` as
      prior-only.

    Example::

        time_s,state,file,activation
        0,relaxed,relaxed_01.csv,
        0,relaxed,relaxed_02.csv,
        0,probe,probe_01_01.csv,1
        0,probe,probe_01_02.csv,1
        60,probe,probe_02_01.csv,0
        60,probe,probe_02_02.csv,0

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    ProbeManifest

    Raises
    ------
    InputError
        For a missing, binary or empty file; missing or unknown columns; a wrong
        number of values; a non-numeric, NaN or infinite time or activation;
        activation outside ``[0, 1]`` or differing within a probe; an unknown state;
        an empty file name, a file listed twice or not found; time that decreases;
        fewer than 2 relaxed files, no probe, or a probe with fewer than 2 files.
    """
    where = str(path)
    folder = Path(path).parent
    table = read_table(path, "a MANIFEST.csv of tap files")
    if not table.header_line:
        raise InputError(
            where,
            "the file is empty (only comments or blank lines)",
            "give a MANIFEST.csv with header time_s,state,file[,activation]",
        )
    head_no = table.header_line
    header = [h.strip().strip('"').lower() for h in table.header]
    allowed = (*PROBE_MANIFEST_COLUMNS, "activation")
    missing = [c for c in PROBE_MANIFEST_COLUMNS if c not in header]
    unknown = [h for h in header if h not in allowed]
    dupes = sorted({h for h in header if header.count(h) > 1})
    if missing or unknown or dupes:
        bits = []
        if missing:
            bits.append(f"missing column(s) {', '.join(missing)}")
        if unknown:
            bits.append(f"unknown column(s) {', '.join(map(repr, unknown))}")
        if dupes:
            bits.append(f"repeated column(s) {', '.join(dupes)}")
        raise InputError(
            f"{where} line {head_no}",
            f"the header is {','.join(header)}; " + "; ".join(bits),
            "use the header time_s,state,file[,activation]",
        )
    col = {h: i for i, h in enumerate(header)}
    has_u = "activation" in col
    if not table.rows:
        raise InputError(where, "the file has a header but no rows", "list the tap files")
    relaxed: list[Path] = []
    groups: list[tuple[float, float | None, list[Path], int]] = []  # time, u, files, line
    seen: dict[Path, int] = {}
    last_t = -math.inf
    for lineno, raw in table.rows:
        cells = [c.strip() for c in raw]
        if len(cells) != len(header):
            raise InputError(
                f"{where} line {lineno}",
                f"expected {len(header)} comma-separated values, found {len(cells)}",
                f"give one value per column of {','.join(header)}",
            )
        t = parse_float(cells[col["time_s"]], where, lineno, "time_s")
        if t < last_t:
            raise InputError(
                f"{where} line {lineno}",
                f"time decreases: {t:.9g} s after {last_t:.9g} s",
                "sort the rows by time_s",
            )
        last_t = t
        state = cells[col["state"]].lower()
        if state not in PROBE_MANIFEST_STATES:
            raise InputError(
                f"{where} line {lineno}",
                f"unknown state {cells[col['state']]!r}",
                f"use one of {', '.join(PROBE_MANIFEST_STATES)}",
            )
        name = cells[col["file"]]
        if not name:
            raise InputError(
                f"{where} line {lineno}", "the file name is empty", "give the tap CSV of this row"
            )
        f = Path(name) if Path(name).is_absolute() else folder / name
        if not f.is_file():
            raise InputError(
                f"{where} line {lineno}",
                f"tap file {name!r} not found in {folder}",
                "give file names relative to the manifest's folder",
            )
        key = f.resolve()
        if key in seen:
            raise InputError(
                f"{where} line {lineno}",
                f"file {name!r} is listed twice (first on line {seen[key]})",
                "list each tap file once",
            )
        seen[key] = lineno
        u: float | None = None
        if has_u and cells[col["activation"]]:
            u = parse_float(cells[col["activation"]], where, lineno, "activation")
            if not 0.0 <= u <= 1.0:
                raise InputError(
                    f"{where} line {lineno}",
                    f"activation {u:.6g} is outside [0, 1]",
                    "give the effort as a fraction of maximal: 1 hold, 0 rest",
                )
        if state == "relaxed":
            relaxed.append(f)
            continue
        if has_u and u is None:
            raise InputError(
                f"{where} line {lineno}",
                "activation is empty on a probe row",
                "give the effort from this probe until the next, 0..1",
            )
        if groups and groups[-1][0] == t:
            if u is not None and groups[-1][1] != u:
                raise InputError(
                    f"{where} line {lineno}",
                    f"activation {u:.6g} differs from {groups[-1][1]:.6g} given "
                    f"for the same probe (time {t:.9g} s) on line {groups[-1][3]}",
                    "give one activation per probe",
                )
            groups[-1][2].append(f)
        else:
            groups.append((t, u, [f], lineno))
    if len(relaxed) < 2:
        raise InputError(
            where,
            f"{len(relaxed)} relaxed tap file(s)",
            "give at least 2 relaxed rows (the reference multiscan)",
        )
    if not groups:
        raise InputError(where, "no probe rows", "give the probes' tap files (state probe)")
    for t, _, files, lineno in groups:
        if len(files) < 2:
            raise InputError(
                f"{where} line {lineno}",
                f"the probe at {t:.9g} s has only {len(files)} tap file",
                "give at least 2 taps per probe",
            )
    return ProbeManifest(
        tuple(relaxed),
        np.array([g[0] for g in groups]),
        np.array([0.0 if g[1] is None else g[1] for g in groups]),
        tuple(tuple(g[2]) for g in groups),
        source=where,
    )


#: The former name of :func:`read_probe_manifest` (a batch's manifest is read by
#: :func:`bayesmuscle.batch.read_batch_manifest`).
read_manifest = read_probe_manifest


def probe_posteriors(
    manifest: ProbeManifest,
    *,
    model: str = "joint",
    state_config: SamplerConfig | None = None,
    tap_duration_s: float = DEFAULT_TAP_DURATION_S,
    rng: RNGLike = None,
) -> ProbePosteriors:
    r"""Each probe's ``Pi_T`` posterior, with the shared relaxed reference.

    Every probe runs :func:`~bayesmuscle.inference.state.analyze_state` (the
    relaxed reference multiscan against that probe's taps; the relaxed taps'
    stage-1 estimates are computed once). Its posterior of
    :math:`z_i = \ln(1 + \Pi_{T,i})` is summarised by a Gaussian. Why in ``z``:
    ``z`` is the state model's sampled coordinate with a *flat* prior, so its
    posterior is proportional to its likelihood and can serve as the likelihood of
    the fatigue fit without counting a prior twice; and it is nearly Gaussian (it is
    :math:`2 \ln(\omega_t/\omega_0)`, a difference of log frequencies), unlike
    ``Pi_T`` itself near 0.

    Every probe shares the relaxed reference, so the probes' errors are correlated
    (with a typical multiscan the reference contributes more than half of each
    probe's variance). With :math:`e = (\ln n_0, \ln\omega_0)` the relaxed-state
    parameters, :math:`V_i` their posterior covariance and :math:`g_i =
    \operatorname{cov}(z_i, e)` from probe ``i``'s draws, the loading
    :math:`B_i = g_i V_i^{-1}` gives

    .. math:: \Sigma_{ij} = B_i \bar V B_j^T \ (i \ne j), \qquad
              \Sigma_{ii} = \operatorname{var}(z_i)

    (:math:`\bar V` the mean of the :math:`V_i`; the residual variance
    :math:`\Sigma_{ii} - B_i \bar V B_i^T` is kept at least 1 % of
    :math:`\Sigma_{ii}`), the linear-Gaussian model of probe errors made of a
    shared reference error and independent probe errors. So the fatigue fit's
    credible intervals carry the taps' uncertainty, counted once.

    Parameters
    ----------
    manifest : ProbeManifest
        From :func:`read_probe_manifest`.
    model : {"joint", "shared", "decrement"}, default "joint"
        Muscle-state model.
    state_config : SamplerConfig, optional
        emcee settings of the state runs (default
        :data:`~bayesmuscle.inference.state.STATE_SAMPLER_CONFIG`).
    tap_duration_s : float, default 0.015
        Duration of the tap force [s] (tap CSVs do not carry it).
    rng : numpy.random.Generator, int or None
        Probe ``i`` uses the ``i``-th child generator.

    Returns
    -------
    ProbePosteriors

    Raises
    ------
    InputError
        For an unreadable tap file, or when fewer than 2 usable taps remain in the
        reference or in a probe.
    """
    from ..inference.state import analyze_state, estimate_tap

    gens = as_generator(rng).spawn(len(manifest))
    rejected: list[tuple[str, str]] = []
    rel_est = []
    for f in manifest.relaxed:
        try:
            rel_est.append(estimate_tap(read_tap_csv(f, tap_duration_s=tap_duration_s)))
        except InputError as exc:
            rejected.append((str(f), exc.problem))
    z_mean, z_var, loads, covs = [], [], [], []
    pi_mean, pi_sd, diags = [], [], []
    for files, g in zip(manifest.probe_files, gens, strict=True):
        recs = [read_tap_csv(f, tap_duration_s=tap_duration_s) for f in files]
        res = analyze_state(rel_est, recs, model=model, config=state_config, rng=g)  # type: ignore[arg-type]
        rejected += [r for r in res.rejected if not any(r[0] == x[0] for x in rejected)]
        pi = res.draws("Pi_T")
        z = np.log1p(pi)
        e = np.stack([np.log(res.draws(v)) for v in ("n_0", "omega_0")])
        C = np.cov(np.vstack([z, e]))
        z_mean.append(float(z.mean()))
        z_var.append(float(C[0, 0]))
        covs.append(C[1:, 1:])
        loads.append(np.linalg.solve(C[1:, 1:], C[1:, 0]))
        pi_mean.append(float(pi.mean()))
        pi_sd.append(float(pi.std(ddof=1)))
        diags.append(res.diagnostics)
    V = np.mean(covs, axis=0)
    B = np.array(loads)  # (N, 2)
    sigma = B @ V @ B.T
    var = np.array(z_var)
    resid = np.maximum(var - np.diag(sigma), 0.01 * var)
    sigma[np.diag_indices_from(sigma)] = np.diag(sigma) + resid
    series = ProbeSeries(
        manifest.probe_time_s,
        manifest.activation,
        np.array(pi_mean),
        np.array(pi_sd),
        source=manifest.source,
    )
    return ProbePosteriors(series, np.array(z_mean), sigma, tuple(rejected), tuple(diags))


def simulate_probe_manifest(
    folder: str | os.PathLike[str],
    curves: FatigueCurves,
    Pi_T_max: float,
    *,
    time_s: ArrayLike,
    activation: ArrayLike,
    Pi_d: float = 0.16,
    f0_hz: float = 15.0,
    k_relaxed: int = 8,
    k_probe: int = 6,
    snr_db: float = 30.0,
    rng: RNGLike = None,
    **multiscan_kwargs: Any,
) -> Path:
    r"""Simulate a fatigue protocol as tap recordings and write its MANIFEST.csv.

    A relaxed reference multiscan (``Pi_T = 0``) and, at each probe time, a
    maximal-effort multiscan of the state
    ``MuscleState(Pi_d, Pi_T_max c(t_i), f0_hz)``
    (:func:`~bayesmuscle.simulate.simulate_muscle`), with ``c`` from
    :func:`~bayesmuscle.fatigue.capacity.simulate_capacity`.

    Parameters
    ----------
    folder : str or path-like
        Output folder (created): ``relaxed_01.csv``, ..., ``probe_01_01.csv``, ...,
        ``MANIFEST.csv`` and ``truth.json``.
    curves : FatigueCurves
        True fatigue law.
    Pi_T_max : float
        True fresh maximal ``Pi_T`` (dimensionless), ``> 0``.
    time_s, activation : array_like
        Probe times [s] and efforts (as SERIES.csv columns).
    Pi_d : float, default 0.16
        Damping complex (relaxed damping ratio).
    f0_hz : float, default 15.0
        Relaxed damped frequency [Hz].
    k_relaxed, k_probe : int, default 8, 6
        Taps of the reference and of each probe.
    snr_db : float, default 30.0
        Signal-to-noise ratio of each tap [dB].
    rng : numpy.random.Generator, int or None
    **multiscan_kwargs
        Passed to :func:`~bayesmuscle.simulate.simulate_muscle` (tap scatter, ...).

    Returns
    -------
    pathlib.Path
        The MANIFEST.csv written.
    """
    from ..model import MuscleState
    from ..simulate import simulate_muscle

    gen = as_generator(rng)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(time_s, dtype=float)
    u = np.asarray(activation, dtype=float)
    pi_t = Pi_T_max * simulate_capacity(t, u, curves)
    kw = {"snr_db": snr_db, **multiscan_kwargs}
    lines = ["time_s,state,file,activation"]
    ref = simulate_muscle(
        MuscleState(Pi_d, float(pi_t[0]), f0_hz), k_relaxed=k_relaxed, k_tensed=0, rng=gen, **kw
    )
    for i, rec in enumerate(ref.relaxed):
        name = f"relaxed_{i + 1:02d}.csv"
        write_tap_csv(rec, out / name)
        lines.append(f"{float(t[0])!r},relaxed,{name},")
    for j, (tj, uj, pj) in enumerate(zip(t.tolist(), u.tolist(), pi_t.tolist(), strict=True)):
        ms = simulate_muscle(
            MuscleState(Pi_d, pj, f0_hz), k_relaxed=0, k_tensed=k_probe, rng=gen, **kw
        )
        for i, rec in enumerate(ms.tensed):
            name = f"probe_{j + 1:02d}_{i + 1:02d}.csv"
            write_tap_csv(rec, out / name)
            lines.append(f"{tj!r},probe,{name},{uj!r}")
    path = out / "MANIFEST.csv"
    atomic_write_text(path, "\n".join(lines) + "\n")
    truth = {
        "curves": dataclasses.asdict(curves),
        "Pi_T_max": float(Pi_T_max),
        "Pi_d": float(Pi_d),
        "f0_hz": float(f0_hz),
        "time_s": t.tolist(),
        "activation": u.tolist(),
        "Pi_T": pi_t.tolist(),
    }
    atomic_write_text(out / "truth.json", json.dumps(truth, indent=2) + "\n")
    return path
