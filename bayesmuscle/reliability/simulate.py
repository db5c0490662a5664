r"""Simulated test-retest studies, written as the device's own per-tap export.

A reliability analysis is judged by what it says about data with known variance
components. :func:`simulate_study` draws them and :func:`write_export` writes the
taps in the format of a MyotonPRO export (docs/physics.md section 4: comma-separated,
decimal commas in quotes, dates ``DD/MM/YYYY``, one row per tap), so the whole path
from the file to ``bayesmuscle reliability`` and ``db compare`` is exercised.

Model of one quantity (F, S, D, R or C) at one site
    .. math::

        y_{s,d,m,t} = \mu + a_s + b_d + \delta_{s,d} + \eta_{s,d,m} + \varepsilon_{s,d,m,t}
                      + c_{s,d},

    subjects :math:`a_s \sim N(0, \sigma_s^2)`, systematic occasion (visit) effects
    :math:`b_d \sim N(0, \sigma_o^2)`, day-to-day variation of a subject
    :math:`\delta \sim N(0, \sigma_{day}^2)`, multiscan-to-multiscan variation
    within a visit :math:`\eta \sim N(0, \sigma_{ms}^2)`, tap noise
    :math:`\varepsilon \sim N(0, \sigma_{tap}^2)`, and a true change
    :math:`c_{s,d}` (``change`` from visit ``change_from`` on, for the subjects in
    ``changed``). Values are rounded to the export's resolution.

Truth of the session means (:meth:`QuantityTruth.sem` etc.)
    A visit's mean over :math:`M` multiscans of :math:`T` taps has within-subject
    variance :math:`\sigma_e^2 = \sigma_{day}^2 + \sigma_{ms}^2/M +
    (\sigma_{tap}^2 + \Delta^2/12)/(MT)` (the rounding adds :math:`\Delta^2/12`
    per tap); ICC(2,1) :math:`= \sigma_s^2/(\sigma_s^2 + \sigma_o^2 + \sigma_e^2)`,
    ICC(3,1) :math:`= \sigma_s^2/(\sigma_s^2 + \sigma_e^2)`, SEM :math:`=
    \sigma_e`, MDC95 :math:`= 1.96\sqrt2\,\sigma_e` (docs/physics.md section 8).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import date, timedelta
from typing import Any

import numpy as np

from .._random import RNGLike, as_generator
from .session import DEFAULT_RESOLUTION, DEVICE_QUANTITIES

__all__ = ["QuantityTruth", "SimulatedStudy", "simulate_study", "write_export"]

#: The export's header (the columns a MyotonPRO export has, in its order).
EXPORT_HEADER = (
    "Measurement ID",
    "Measurement time",
    "Iteration",
    "Subject",
    "Pattern",
    "Object",
    "Location",
    "Position",
    "Side",
    "State",
    "Frequency",
    "Stiffness",
    "Decrement",
    "Relaxation",
    "Creep",
    "Taptime",
    "Operator",
)
_COLUMN = {
    "F_hz": "Frequency",
    "S_n_per_m": "Stiffness",
    "D": "Decrement",
    "R_ms": "Relaxation",
    "C": "Creep",
}


@dataclass(frozen=True)
class QuantityTruth:
    r"""Variance components of one quantity at one site (module docstring), in its unit.

    Parameters
    ----------
    mean : float
        Population mean :math:`\mu`.
    sd_subject, sd_occasion, sd_day, sd_multiscan, sd_tap : float
        :math:`\sigma_s, \sigma_o, \sigma_{day}, \sigma_{ms}, \sigma_{tap}`.
    change : float, default 0
        True change of the changed subjects.
    """

    mean: float
    sd_subject: float
    sd_occasion: float = 0.0
    sd_day: float = 0.0
    sd_multiscan: float = 0.0
    sd_tap: float = 0.0
    change: float = 0.0

    def __post_init__(self) -> None:
        for name in ("sd_subject", "sd_occasion", "sd_day", "sd_multiscan", "sd_tap"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0")

    def within_var(self, n_multiscans: int, n_taps: int, resolution: float = 0.0) -> float:
        r""":math:`\sigma_e^2` of a visit mean over ``n_multiscans`` x ``n_taps`` taps."""
        tap = self.sd_tap**2 + resolution**2 / 12.0
        return self.sd_day**2 + self.sd_multiscan**2 / n_multiscans + tap / (n_multiscans * n_taps)

    def sem(self, n_multiscans: int, n_taps: int, resolution: float = 0.0) -> float:
        r"""SEM :math:`= \sigma_e` of a visit mean."""
        return math.sqrt(self.within_var(n_multiscans, n_taps, resolution))

    def mdc95(self, n_multiscans: int, n_taps: int, resolution: float = 0.0) -> float:
        r"""MDC95 :math:`= 1.96\sqrt2\,\sigma_e` of a visit mean."""
        return 1.96 * math.sqrt(2.0) * self.sem(n_multiscans, n_taps, resolution)

    def icc_2_1(self, n_multiscans: int, n_taps: int, resolution: float = 0.0) -> float:
        """ICC(2,1) of visit means (absolute agreement)."""
        s2 = self.sd_subject**2
        e2 = self.within_var(n_multiscans, n_taps, resolution)
        return s2 / (s2 + self.sd_occasion**2 + e2)

    def icc_3_1(self, n_multiscans: int, n_taps: int, resolution: float = 0.0) -> float:
        """ICC(3,1) of visit means (consistency)."""
        s2 = self.sd_subject**2
        return s2 / (s2 + self.within_var(n_multiscans, n_taps, resolution))


#: Plausible relaxed-muscle truth per quantity: population mean and sd between
#: subjects from the relaxed adult ranges of docs/physics.md section 4, day-to-day and tap
#: scatter from the reported CVs (3-11 %).
DEFAULT_TRUTH: Mapping[str, QuantityTruth] = {
    "F_hz": QuantityTruth(15.0, 1.5, 0.1, 0.4, 0.2, 0.3),
    "S_n_per_m": QuantityTruth(300.0, 40.0, 3.0, 10.0, 5.0, 8.0),
    "D": QuantityTruth(1.3, 0.15, 0.01, 0.05, 0.03, 0.06),
    "R_ms": QuantityTruth(20.0, 3.0, 0.2, 0.8, 0.4, 0.6),
    "C": QuantityTruth(1.4, 0.2, 0.01, 0.05, 0.03, 0.04),
}


@dataclass(frozen=True)
class SimulatedStudy:
    """A simulated study: its taps and the truth behind them.

    Attributes
    ----------
    rows : list of dict
        One per tap, keys of :data:`EXPORT_HEADER` (numbers unrounded floats).
    truth : mapping of str to QuantityTruth
    n_multiscans, n_taps : int
        Per visit.
    changed : tuple of str
        Subjects with a true change (from visit ``change_from``, 0-based).
    change_from : int
    sites : tuple of (str, str)
        ``(pattern, side)``.
    dates : tuple of datetime.date
        The visits' dates (the same for every subject).
    occasion_effects : mapping
        The occasion effects drawn, ``{(pattern, side, quantity): array (n_visits,)}``
        (for the truth of ICC(2,1): the variance of the study's own occasions).
    """

    rows: list[dict[str, Any]]
    truth: Mapping[str, QuantityTruth]
    n_multiscans: int
    n_taps: int
    changed: tuple[str, ...]
    change_from: int
    sites: tuple[tuple[str, str], ...]
    dates: tuple[date, ...] = field(default=())
    occasion_effects: Mapping[tuple[str, str, str], Any] = field(default_factory=dict)

    def icc_2_1(self, site: tuple[str, str], quantity: str, resolution: float = 0.0) -> float:
        """True ICC(2,1) of visit means with the study's own occasion effects."""
        t = self.truth[quantity]
        s2 = t.sd_subject**2
        e2 = t.within_var(self.n_multiscans, self.n_taps, resolution)
        b = np.asarray(self.occasion_effects[(*site, quantity)])
        theta = float(np.var(b, ddof=1)) if b.size > 1 else 0.0
        return s2 / (s2 + theta + e2)


def simulate_study(
    n_subjects: int = 20,
    n_visits: int = 2,
    *,
    n_multiscans: int = 2,
    n_taps: int = 5,
    sites: Sequence[tuple[str, str]] = (("Gastrocnemius", "Left"),),
    truth: Mapping[str, QuantityTruth] | None = None,
    changed: Sequence[int] = (),
    change_from: int = 1,
    operators: Sequence[str] = ("A",),
    start: date = date(2026, 3, 16),
    days_between: int = 7,
    dof: float | None = None,
    object_name: str | None = None,
    rng: RNGLike = None,
) -> SimulatedStudy:
    """Draw a test-retest study (module docstring).

    Parameters
    ----------
    n_subjects, n_visits : int
        Subjects ``S01...`` and visits per subject (one date each).
    n_multiscans, n_taps : int
        Multiscans per visit and taps per multiscan.
    sites : sequence of (str, str)
        ``(pattern, side)`` of each site; each site's effects are independent.
    truth : mapping, optional
        :class:`QuantityTruth` per quantity of :data:`~bayesmuscle.reliability.
        session.DEVICE_QUANTITIES` (default :data:`DEFAULT_TRUTH`).
    changed : sequence of int
        0-based indices of subjects with a true change ``truth[q].change``.
    change_from : int, default 1
        First visit (0-based) with the change.
    operators : sequence of str
        With several, visit ``d`` is measured by ``operators[d % len(operators)]``.
    start : datetime.date
        Date of the first visit (the default, the 16th, makes the file's day-first
        dates unambiguous).
    days_between : int
        Days between visits.
    dof : float, optional
        Draw every effect from a Student-t with these degrees of freedom (> 2),
        scaled to unit variance and clipped at 5 sd: heavy tails, for checks on
        misspecified data.
    object_name : str, optional
        The Object of every site (default: its pattern), e.g. one Object measured in
        a reference and a loaded Pattern.
    rng : numpy.random.Generator, int or None

    Returns
    -------
    SimulatedStudy
    """
    gen = as_generator(rng)
    truth = dict(DEFAULT_TRUTH if truth is None else truth)
    if set(truth) != set(DEVICE_QUANTITIES):
        raise ValueError(f"truth must give every one of {', '.join(DEVICE_QUANTITIES)}")
    if min(n_subjects, n_visits, n_multiscans, n_taps) < 1:
        raise ValueError("need at least one subject, visit, multiscan and tap")
    if dof is not None and not dof > 2:
        raise ValueError("dof must be > 2 (a finite variance)")
    dates = tuple(start + timedelta(days=days_between * d) for d in range(n_visits))
    rows: list[dict[str, Any]] = []
    changed_set = set(changed)
    occasion_effects = {}

    def noise(shape):
        if dof is None:
            return gen.standard_normal(shape)
        # heavy-tailed but physical: beyond 5 sd a device value would leave the
        # export's admitted range (a negative relaxation time)
        return np.clip(gen.standard_t(dof, shape) * math.sqrt((dof - 2) / dof), -5.0, 5.0)

    for pattern, side in sites:
        eff = {}
        for q, t in truth.items():
            eff[q] = (
                t.mean + t.sd_subject * noise(n_subjects),
                t.sd_occasion * noise(n_visits),
                t.sd_day * noise((n_subjects, n_visits)),
                t.sd_multiscan * noise((n_subjects, n_visits, n_multiscans)),
                t.sd_tap * noise((n_subjects, n_visits, n_multiscans, n_taps)),
            )
            occasion_effects[(pattern, side, q)] = eff[q][1]
        for s in range(n_subjects):
            for d in range(n_visits):
                for m in range(n_multiscans):
                    for t_ in range(n_taps):
                        row = {
                            "Measurement ID": d + 1,
                            "Measurement time": dates[d],
                            "Iteration": t_ + 1,
                            "Subject": f"S{s + 1:02d}",
                            "Pattern": pattern,
                            "Object": object_name or pattern,
                            "Location": "Central",
                            "Position": "Lying",
                            "Side": side,
                            "State": "Relaxed",
                            "Taptime": 15,
                            "Operator": operators[d % len(operators)],
                        }
                        for q, (subj, occ, day, ms, tap) in eff.items():
                            shift = truth[q].change if s in changed_set and d >= change_from else 0
                            value = subj[s] + occ[d] + day[s, d] + ms[s, d, m] + tap[s, d, m, t_]
                            row[_COLUMN[q]] = value + shift
                        rows.append(row)
    return SimulatedStudy(
        rows,
        truth,
        n_multiscans,
        n_taps,
        tuple(f"S{s + 1:02d}" for s in sorted(changed_set)),
        change_from,
        tuple(sites),
        dates,
        occasion_effects,
    )


def _decimal(value: float, step: float) -> str:
    digits = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{round(value / step) * step:.{digits}f}".replace(".", ",")


def write_export(
    study: SimulatedStudy,
    path=None,
    *,
    resolution: Mapping[str, float] | None = None,
    operator_column: bool = False,
) -> str:
    """The study's taps as a device export (CSV text), also written to ``path`` if given.

    Parameters
    ----------
    study : SimulatedStudy
    path : str or path-like, optional
    resolution : mapping, optional
        Rounding step per quantity (default the device's,
        :data:`~bayesmuscle.reliability.session.DEFAULT_RESOLUTION`).
    operator_column : bool, default False
        Include the ``Operator`` column.

    Returns
    -------
    str
    """
    res = {**DEFAULT_RESOLUTION, **(resolution or {})}
    header = [h for h in EXPORT_HEADER if operator_column or h != "Operator"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in study.rows:
        out = []
        for h in header:
            v = row[h]
            if h == "Measurement time":
                out.append(v.strftime("%d/%m/%Y"))
            elif h in _COLUMN.values():
                q = next(k for k, c in _COLUMN.items() if c == h)
                out.append(_decimal(float(v), res[q]))
            else:
                out.append(str(v))
        writer.writerow(out)
    text = buf.getvalue()
    if path is not None:
        from ..recording import atomic_write_text

        atomic_write_text(path, text)
    return text
