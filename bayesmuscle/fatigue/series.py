"""Fatigue protocol files and their simulators.

SERIES.csv
    Header ``time_s,activation,Pi_T_mean,Pi_T_sd``; one row per maximal-effort
    probe. ``time_s`` [s] strictly increases; ``activation`` (the effort ``u``, in
    ``[0, 1]``, 1 a maximal hold, 0 rest) holds from the row's time until the next
    row's time; ``Pi_T_mean`` and ``Pi_T_sd`` (dimensionless, ``sd > 0``) are the
    probe's measurement of ``Pi_T`` at that time. The muscle is taken as fresh
    (``c = 1``) at the first row. Predicted means: ``Pi_T_max * c(time_s)``
    (:func:`~bayesmuscle.fatigue.capacity.probe_pi_t`).
ENDURANCE.csv
    Header ``relative_load,endurance_s``; one row per fresh hold to task failure:
    the load as a fraction of fresh MVC in ``(0, 1)`` and the time to failure [s],
    ``> 0``.

Lines starting with ``#`` and blank lines are ignored; a UTF-8 byte-order mark is
allowed. Every problem raises :class:`bayesmuscle.errors.InputError` naming the file
(and line), the problem and the fix: missing or misspelt header, empty file or no
data rows, a wrong number of values, non-numeric, NaN or infinite values, time
that decreases or repeats, ``Pi_T_sd <= 0``, activation outside ``[0, 1]``,
relative load outside ``(0, 1)``, endurance ``<= 0``, and binary files.

Simulators: :func:`simulate_protocol` (the benchmark protocol: a 2-min maximal
hold probed every 10 s, then rest to 15 min) and :func:`simulate_endurance_trials`.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import header_error, parse_float, read_table
from .._random import RNGLike, as_generator
from ..errors import InputError
from ..recording import atomic_write_text
from .capacity import FatigueCurves, probe_pi_t

__all__ = [
    "BENCHMARK_ENDURANCE_LOADS",
    "ENDURANCE_HEADER",
    "REST_PROBE_OFFSETS_S",
    "SERIES_HEADER",
    "EnduranceTrials",
    "ProbeSeries",
    "benchmark_protocol",
    "read_endurance",
    "read_series",
    "simulate_endurance_trials",
    "simulate_protocol",
    "write_endurance",
    "write_series",
]

#: Columns of SERIES.csv and ENDURANCE.csv, also the fields of :class:`ProbeSeries`
#: and :class:`EnduranceTrials` (the writers rely on it).
SERIES_HEADER = ("time_s", "activation", "Pi_T_mean", "Pi_T_sd")
ENDURANCE_HEADER = ("relative_load", "endurance_s")

#: Probe times during the rest after the hold, seconds after the hold ends: spacing
#: grows from 5 s to 2 min, ending 13 min after a 2-min hold (15 min in all).
REST_PROBE_OFFSETS_S = (
    5.0,
    10.0,
    20.0,
    30.0,
    45.0,
    60.0,
    90.0,
    120.0,
    180.0,
    240.0,
    330.0,
    420.0,
    540.0,
    660.0,
    780.0,
)

#: Relative loads of the four endurance trials of the fatigue benchmark.
BENCHMARK_ENDURANCE_LOADS = (0.3, 0.5, 0.7, 0.9)

Where = Callable[[int], str]


def _readonly(x: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(x, dtype=float).ravel()
    arr.setflags(write=False)
    return arr


def _check_series(
    time_s: NDArray, activation: NDArray, mean: NDArray, sd: NDArray, where: Where
) -> None:
    """Value checks shared by the reader and :class:`ProbeSeries` (row index -> place)."""
    for name, col in (
        ("time_s", time_s),
        ("activation", activation),
        ("Pi_T_mean", mean),
        ("Pi_T_sd", sd),
    ):
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise InputError(
                where(int(bad[0])), f"{name} is NaN or infinite", "give finite values"
            )
    steps = np.flatnonzero(np.diff(time_s) <= 0.0)
    if steps.size:
        k = int(steps[0]) + 1
        verb = "repeats" if time_s[k] == time_s[k - 1] else "decreases"
        raise InputError(
            where(k),
            f"time {verb}: {time_s[k]:.9g} s after {time_s[k - 1]:.9g} s",
            "sort the probes by time; every row needs its own, later time",
        )
    bad = np.flatnonzero((activation < 0.0) | (activation > 1.0))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            where(k),
            f"activation {activation[k]:.6g} is outside [0, 1]",
            "give the effort as a fraction of maximal: 1 for a maximal hold, 0 for rest",
        )
    bad = np.flatnonzero(sd <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            where(k),
            f"Pi_T_sd {sd[k]:.6g} is not positive",
            "give each probe's standard deviation, a positive number",
        )


def _check_endurance(load: NDArray, endurance: NDArray, where: Where) -> None:
    for name, col in (("relative_load", load), ("endurance_s", endurance)):
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise InputError(
                where(int(bad[0])), f"{name} is NaN or infinite", "give finite values"
            )
    bad = np.flatnonzero((load <= 0.0) | (load >= 1.0))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            where(k),
            f"relative_load {load[k]:.6g} is outside (0, 1)",
            "give the load as a fraction of fresh maximal force, e.g. 0.5 for 50 % MVC",
        )
    bad = np.flatnonzero(endurance <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            where(k),
            f"endurance_s {endurance[k]:.6g} is not positive",
            "give the time to task failure in seconds",
        )


@dataclass(frozen=True, eq=False)
class ProbeSeries:
    """A fatigue protocol: maximal-effort probes of ``Pi_T`` under a known effort.

    Parameters
    ----------
    time_s : array_like
        Probe times [s], strictly increasing.
    activation : array_like
        Effort in ``[0, 1]`` from each probe's time until the next one's.
    Pi_T_mean : array_like
        Measured ``Pi_T`` at each probe (dimensionless).
    Pi_T_sd : array_like
        Its standard deviation (dimensionless), ``> 0``.
    source : str, default "ProbeSeries"
        Where the data came from (used in error messages).

    Raises
    ------
    InputError
        For unequal lengths, no rows, or any of the value problems of a SERIES.csv.

    Notes
    -----
    Arrays are stored as read-only copies. Equality is identity.
    """

    time_s: NDArray[np.float64]
    activation: NDArray[np.float64]
    Pi_T_mean: NDArray[np.float64]
    Pi_T_sd: NDArray[np.float64]
    source: str = "ProbeSeries"

    def __post_init__(self) -> None:
        try:
            cols = [_readonly(getattr(self, n)) for n in SERIES_HEADER]
        except (TypeError, ValueError) as exc:
            raise InputError(
                self.source, "the columns must be numbers", "give numeric arrays"
            ) from exc
        if len({c.size for c in cols}) != 1:
            raise InputError(
                self.source,
                f"columns of unequal length {[c.size for c in cols]}",
                "give one value per probe in every column",
            )
        if cols[0].size == 0:
            raise InputError(self.source, "no probes", "give at least one probe")
        t, u, m, sd = cols
        _check_series(t, u, m, sd, where=lambda k: f"{self.source} index {k}")
        for name, col in zip(SERIES_HEADER, cols, strict=True):
            object.__setattr__(self, name, col)

    def __len__(self) -> int:
        return int(self.time_s.size)


@dataclass(frozen=True, eq=False)
class EnduranceTrials:
    """Fresh holds to task failure: relative load and endurance time.

    Parameters
    ----------
    relative_load : array_like
        Load as a fraction of fresh MVC, in ``(0, 1)``.
    endurance_s : array_like
        Time to task failure [s], ``> 0``.
    source : str, default "EnduranceTrials"
        Where the data came from (used in error messages).

    Raises
    ------
    InputError
        For unequal lengths, no rows, or values out of range.
    """

    relative_load: NDArray[np.float64]
    endurance_s: NDArray[np.float64]
    source: str = "EnduranceTrials"

    def __post_init__(self) -> None:
        try:
            load, endurance = _readonly(self.relative_load), _readonly(self.endurance_s)
        except (TypeError, ValueError) as exc:
            raise InputError(
                self.source, "the columns must be numbers", "give numeric arrays"
            ) from exc
        if load.size != endurance.size:
            raise InputError(
                self.source,
                f"columns of unequal length [{load.size}, {endurance.size}]",
                "give one endurance time per load",
            )
        if load.size == 0:
            raise InputError(self.source, "no trials", "give at least one trial")
        _check_endurance(load, endurance, where=lambda k: f"{self.source} index {k}")
        object.__setattr__(self, "relative_load", load)
        object.__setattr__(self, "endurance_s", endurance)

    def __len__(self) -> int:
        return int(self.relative_load.size)


# ---------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------


def _read_table(
    path: str | os.PathLike[str], header: tuple[str, ...], what: str
) -> tuple[list[NDArray[np.float64]], Where]:
    """The columns of a CSV table with ``header``, and row index -> ``"path line N"``."""
    where = str(path)
    text = read_table(path, what)
    if not text.header_line:
        raise InputError(where, "the file is empty (only comments or blank lines)", f"give {what}")
    first_no = text.header_line
    if len(text.header) == 1 and ";" in text.header[0]:
        raise InputError(
            f"{where} line {first_no}",
            "the file is semicolon-separated",
            f"save it comma-separated with a decimal point, header {','.join(header)}",
        )
    found = [h.strip().strip('"') for h in text.header]
    if [h.lower() for h in found] != [h.lower() for h in header]:
        try:
            [float(h) for h in found]
        except ValueError:
            raise header_error(where, found, header) from None
        raise InputError(
            f"{where} line {first_no}",
            "the header line is missing (the first line holds numbers)",
            f"add the header line {','.join(header)}",
        )
    rows = text.rows
    if not rows:
        raise InputError(where, "the file has a header but no data rows", f"give {what} with data")
    table = np.empty((len(rows), len(header)))
    for k, (lineno, cells) in enumerate(rows):
        if len(cells) != len(header):
            raise InputError(
                f"{where} line {lineno}",
                f"expected {len(header)} comma-separated values, found {len(cells)}",
                f"give one value per column of {','.join(header)}, with a decimal point",
            )
        for j, (cell, name) in enumerate(zip(cells, header, strict=True)):
            table[k, j] = parse_float(cell, where, lineno, name)
    return list(table.T), lambda k: f"{where} line {rows[k][0]}"


def read_series(path: str | os.PathLike[str]) -> ProbeSeries:
    """Read a SERIES.csv protocol file (format in the module docstring).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    ProbeSeries
        With ``source`` the path.

    Raises
    ------
    InputError
        For every problem listed in the module docstring, with the line number.
    """
    cols, at_line = _read_table(path, SERIES_HEADER, "a SERIES.csv fatigue protocol")
    t, u, m, sd = cols
    _check_series(t, u, m, sd, where=at_line)
    return ProbeSeries(t, u, m, sd, source=str(path))


def read_endurance(path: str | os.PathLike[str]) -> EnduranceTrials:
    """Read an ENDURANCE.csv file of fresh holds to failure (module docstring).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    EnduranceTrials
        With ``source`` the path.

    Raises
    ------
    InputError
        For every problem listed in the module docstring, with the line number.
    """
    cols, at_line = _read_table(path, ENDURANCE_HEADER, "an ENDURANCE.csv of endurance trials")
    load, et = cols
    _check_endurance(load, et, where=at_line)
    return EnduranceTrials(load, et, source=str(path))


def _write_table(
    path: str | os.PathLike[str], header: tuple[str, ...], data: ProbeSeries | EnduranceTrials
) -> Path:
    """Write the columns of ``data`` named by ``header`` (its field names) as a CSV."""
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    for row in zip(*(getattr(data, name) for name in header), strict=True):
        buf.write(",".join(repr(float(x)) for x in row) + "\n")
    p = Path(path)
    atomic_write_text(p, buf.getvalue())
    return p


def write_series(path: str | os.PathLike[str], series: ProbeSeries) -> Path:
    """Write a :class:`ProbeSeries` as SERIES.csv (full precision, atomically).

    Parameters
    ----------
    path : str or path-like
    series : ProbeSeries

    Returns
    -------
    pathlib.Path
        The written file.
    """
    if not isinstance(series, ProbeSeries):
        raise TypeError("series must be a ProbeSeries")
    return _write_table(path, SERIES_HEADER, series)


def write_endurance(path: str | os.PathLike[str], trials: EnduranceTrials) -> Path:
    """Write :class:`EnduranceTrials` as ENDURANCE.csv (full precision, atomically).

    Parameters
    ----------
    path : str or path-like
    trials : EnduranceTrials

    Returns
    -------
    pathlib.Path
        The written file.
    """
    if not isinstance(trials, EnduranceTrials):
        raise TypeError("trials must be an EnduranceTrials")
    return _write_table(path, ENDURANCE_HEADER, trials)


# ---------------------------------------------------------------------------
# simulators
# ---------------------------------------------------------------------------


def benchmark_protocol(
    *,
    hold_s: float = 120.0,
    hold_probe_interval_s: float = 10.0,
    rest_probe_offsets_s: Sequence[float] = REST_PROBE_OFFSETS_S,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Probe times and efforts of the benchmark protocol, without measurements.

    A maximal hold (``activation = 1``) from 0 to ``hold_s`` probed every
    ``hold_probe_interval_s`` (at 0 and at ``hold_s`` included), then rest
    (``activation = 0``) probed at ``hold_s + rest_probe_offsets_s``. The defaults
    give 13 + 15 = 28 probes over 15 min.

    Parameters
    ----------
    hold_s : float, default 120.0
        Duration of the maximal hold [s].
    hold_probe_interval_s : float, default 10.0
        Probe spacing during the hold [s]; must divide ``hold_s``.
    rest_probe_offsets_s : sequence of float, default REST_PROBE_OFFSETS_S
        Probe times after the end of the hold [s], positive, increasing.

    Returns
    -------
    time_s, activation : numpy.ndarray
        As the SERIES.csv columns.
    """
    if not (hold_s > 0.0 and hold_probe_interval_s > 0.0):
        raise ValueError("hold_s and hold_probe_interval_s must be positive")
    n = hold_s / hold_probe_interval_s
    if abs(n - round(n)) > 1e-9:
        raise ValueError("hold_probe_interval_s must divide hold_s")
    offsets = np.asarray(rest_probe_offsets_s, dtype=float)
    if offsets.ndim != 1 or np.any(offsets <= 0.0) or np.any(np.diff(offsets) <= 0.0):
        raise ValueError("rest_probe_offsets_s must be positive and strictly increasing")
    hold_t = hold_probe_interval_s * np.arange(round(n) + 1)
    time_s = np.concatenate([hold_t, hold_s + offsets])
    activation = np.where(time_s < hold_s - 1e-9, 1.0, 0.0)
    return time_s.astype(float), activation.astype(float)


def simulate_protocol(
    curves: FatigueCurves,
    Pi_T_max: float,
    *,
    probe_rel_sd: float = 0.05,
    hold_s: float = 120.0,
    hold_probe_interval_s: float = 10.0,
    rest_probe_offsets_s: Sequence[float] = REST_PROBE_OFFSETS_S,
    rng: RNGLike = None,
) -> ProbeSeries:
    """Simulate the benchmark protocol: a maximal hold, then rest, with probes.

    Schedule from :func:`benchmark_protocol`; the probe at ``t`` measures
    ``Pi_T_max * c(t)`` (:func:`~bayesmuscle.fatigue.capacity.probe_pi_t`) with
    Gaussian error of standard deviation ``probe_rel_sd`` times that true value,
    which is also the reported ``Pi_T_sd`` (so the stated uncertainty is the true one).

    Parameters
    ----------
    curves : FatigueCurves
        True fatigue law.
    Pi_T_max : float
        True fresh ``Pi_T`` at maximal effort (dimensionless), ``> 0``.
    probe_rel_sd : float, default 0.05
        Relative probe standard deviation (5 %), ``> 0``.
    hold_s, hold_probe_interval_s, rest_probe_offsets_s
        As in :func:`benchmark_protocol`.
    rng : numpy.random.Generator, int or None
        Random source (:func:`bayesmuscle._random.as_generator`).

    Returns
    -------
    ProbeSeries
    """
    if not probe_rel_sd > 0.0:
        raise ValueError(f"probe_rel_sd must be positive, got {probe_rel_sd}")
    gen = as_generator(rng)
    time_s, activation = benchmark_protocol(
        hold_s=hold_s,
        hold_probe_interval_s=hold_probe_interval_s,
        rest_probe_offsets_s=rest_probe_offsets_s,
    )
    truth = probe_pi_t(time_s, activation, curves, Pi_T_max)
    sd = probe_rel_sd * truth
    mean = truth + sd * gen.standard_normal(truth.size)
    return ProbeSeries(time_s, activation, mean, sd, source="simulate_protocol")


def simulate_endurance_trials(
    curves: FatigueCurves,
    loads: ArrayLike = BENCHMARK_ENDURANCE_LOADS,
    scatter: float = 0.08,
    rng: RNGLike = None,
) -> EnduranceTrials:
    r"""Simulate fresh holds to failure with multiplicative log-normal scatter.

    .. math:: ET_{obs} = b_0 u^{b_1} \exp(\sigma z), \qquad z \sim N(0, 1)

    (the incremental law reproduces ``b0 u**b1`` exactly on
    :data:`~bayesmuscle.fatigue.capacity.EXACT_LOAD_RANGE`).

    Parameters
    ----------
    curves : FatigueCurves
        True curves (``b0_s``, ``b1`` are used).
    loads : array_like, default BENCHMARK_ENDURANCE_LOADS
        Relative loads in ``(0, 1)``.
    scatter : float, default 0.08
        Log-standard deviation ``sigma`` (8 %), ``>= 0``.
    rng : numpy.random.Generator, int or None
        Random source.

    Returns
    -------
    EnduranceTrials
    """
    u = np.asarray(loads, dtype=float).ravel()
    if u.size == 0 or not np.all((u > 0.0) & (u < 1.0)):
        raise ValueError("loads must be non-empty and lie in (0, 1)")
    if not scatter >= 0.0:
        raise ValueError(f"scatter must be non-negative, got {scatter}")
    gen = as_generator(rng)
    et = np.asarray(curves.endurance_s(u)) * np.exp(scatter * gen.standard_normal(u.size))
    return EnduranceTrials(u, et, source="simulate_endurance_trials")
