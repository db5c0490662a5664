r"""A broad family of fatigue protocols: schedules, simulated series and true parameters.

Why a module of its own: the benchmark protocol of
:func:`~bayesmuscle.fatigue.series.benchmark_protocol` is one schedule; the fit must
be right on any. :class:`Protocol` describes a schedule by the features a
laboratory chooses (hold length, sustained or intermittent effort, probe spacing,
rest length), :func:`schedule` turns it into SERIES.csv rows, and
:func:`simulate_family` draws protocols and true parameters independently of the
inference prior (``truth_distribution``), for benchmarks and tests.

Schedule (one SERIES.csv row per probe; a row's effort holds until the next row)
    * Fatigue phase, ``0 <= t < hold_s``: sustained effort ``effort`` probed every
      ``probe_interval_s``; or, if ``duty_on_s`` is given, intermittent cycles of
      ``duty_on_s`` at ``effort`` and ``duty_off_s`` at rest, probed at every switch
      (the format needs a row where the effort changes) and every
      ``probe_interval_s`` within longer phases.
    * Recovery phase, ``hold_s < t <= hold_s + rest_s``: rest, probed from
      ``probe_interval_s`` after the hold with spacings growing by the factor
      ``rest_growth`` (1 = even spacing), the last probe at the end of the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._random import RNGLike, as_generator
from .capacity import ENDURANCE_POWER_LAW, FatigueCurves, probe_pi_t
from .series import EnduranceTrials, ProbeSeries, simulate_endurance_trials

__all__ = ["Protocol", "SimulatedProtocol", "schedule", "simulate_family", "simulate_series"]


@dataclass(frozen=True)
class Protocol:
    """A fatigue protocol's schedule (module docstring).

    Parameters
    ----------
    hold_s : float
        Length of the fatigue phase [s], ``> 0``.
    probe_interval_s : float
        Probe spacing during the fatigue phase, and the first rest probe's delay [s].
    rest_s : float
        Length of the recovery phase [s], ``>= 0`` (0: no rest probes).
    rest_growth : float, default 1.4
        Factor by which rest probe spacings grow (``>= 1``).
    duty_on_s, duty_off_s : float, optional
        Intermittent effort: on and off phase lengths [s] (both or neither).
    effort : float, default 1.0
        Effort ``u`` of the on phases (1 = maximal).
    """

    hold_s: float
    probe_interval_s: float
    rest_s: float
    rest_growth: float = 1.4
    duty_on_s: float | None = None
    duty_off_s: float | None = None
    effort: float = 1.0

    def __post_init__(self) -> None:
        if not (self.hold_s > 0 and self.probe_interval_s > 0 and self.rest_s >= 0):
            raise ValueError("hold_s and probe_interval_s must be positive, rest_s >= 0")
        if not self.rest_growth >= 1.0:
            raise ValueError("rest_growth must be >= 1")
        if (self.duty_on_s is None) != (self.duty_off_s is None):
            raise ValueError("give both duty_on_s and duty_off_s, or neither")
        if self.duty_on_s is not None and not (self.duty_on_s > 0 and self.duty_off_s > 0):  # type: ignore[operator]
            raise ValueError("duty phases must be positive")
        if not 0.0 < self.effort <= 1.0:
            raise ValueError("effort must lie in (0, 1]")

    @property
    def intermittent(self) -> bool:
        """Whether the fatigue phase alternates effort and rest."""
        return self.duty_on_s is not None


def _fill(a: float, b: float, step: float) -> list[float]:
    """Times a, a + step, ... strictly below b."""
    n = max(1, math.ceil((b - a) / step - 1e-9))
    return [a + k * step for k in range(n) if a + k * step < b - 1e-9]


def schedule(protocol: Protocol) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Probe times [s] and efforts of a protocol (SERIES.csv ``time_s``, ``activation``).

    Parameters
    ----------
    protocol : Protocol

    Returns
    -------
    time_s, activation : numpy.ndarray
    """
    p = protocol
    times: list[float] = []
    acts: list[float] = []
    if not p.intermittent:
        for t in _fill(0.0, p.hold_s, p.probe_interval_s):
            times.append(t)
            acts.append(p.effort)
    else:
        t0 = 0.0
        on, off = float(p.duty_on_s), float(p.duty_off_s)  # type: ignore[arg-type]
        while t0 < p.hold_s - 1e-9:
            t_on_end = min(t0 + on, p.hold_s)
            for t in _fill(t0, t_on_end, p.probe_interval_s):
                times.append(t)
                acts.append(p.effort)
            t_off_end = min(t_on_end + off, p.hold_s)
            if t_off_end > t_on_end + 1e-9:
                for t in _fill(t_on_end, t_off_end, p.probe_interval_s):
                    times.append(t)
                    acts.append(0.0)
            t0 = t_off_end
    times.append(p.hold_s)
    acts.append(0.0)
    if p.rest_s > 0:
        t, step = p.hold_s, p.probe_interval_s
        end = p.hold_s + p.rest_s
        while t + step < end - 0.5 * step:
            t += step
            times.append(t)
            acts.append(0.0)
            step *= p.rest_growth
        times.append(end)
        acts.append(0.0)
    return np.array(times), np.array(acts)


def simulate_series(
    protocol: Protocol,
    curves: FatigueCurves,
    Pi_T_max: float,
    *,
    probe_rel_sd: float = 0.05,
    sd_of: str = "truth",
    rng: RNGLike = None,
) -> ProbeSeries:
    """Probes of a protocol: ``Pi_T_max c(t)`` with Gaussian error of relative sd ``probe_rel_sd``.

    Parameters
    ----------
    protocol : Protocol
    curves : FatigueCurves
    Pi_T_max : float
    probe_rel_sd : float, default 0.05
    sd_of : {"truth", "observed"}, default "truth"
        The reported ``Pi_T_sd``: ``probe_rel_sd`` times the true value (the stated
        sd is the true one), or times the observed value (as a user who knows only
        the relative precision of the device would state it).
    rng : numpy.random.Generator, int or None

    Returns
    -------
    ProbeSeries
    """
    if sd_of not in ("truth", "observed"):
        raise ValueError("sd_of must be 'truth' or 'observed'")
    gen = as_generator(rng)
    t, u = schedule(protocol)
    truth = probe_pi_t(t, u, curves, Pi_T_max)
    mean = truth * (1.0 + probe_rel_sd * gen.standard_normal(truth.size))
    mean = np.maximum(mean, 1e-3 * truth)
    sd = probe_rel_sd * (truth if sd_of == "truth" else mean)
    return ProbeSeries(t, u, mean, sd, source="simulate_series")


@dataclass(frozen=True)
class SimulatedProtocol:
    """One member of :func:`simulate_family`: its features, truth and data."""

    protocol: Protocol
    probe_rel_sd: float
    curves: FatigueCurves
    Pi_T_max: float
    series: ProbeSeries
    endurance: EnduranceTrials | None

    @property
    def truth(self) -> dict[str, float]:
        """The six true parameters."""
        c = self.curves
        return {
            "Pi_T_max": self.Pi_T_max,
            "c_inf": c.c_inf,
            "tau_F_s": c.tau_F_s,
            "tau_R_s": c.tau_R_s,
            "b0_s": c.b0_s,
            "b1": c.b1,
        }

    @property
    def features(self) -> dict[str, float | str]:
        """Protocol features for the error decomposition."""
        p = self.protocol
        t, u = self.series.time_s, self.series.activation
        n_fat = int(np.sum(t < p.hold_s))
        return {
            "hold_s": p.hold_s,
            "probe_interval_s": p.probe_interval_s,
            "rest_s": p.rest_s,
            "duty": "sustained" if not p.intermittent else f"{p.duty_on_s:g}/{p.duty_off_s:g}",
            "probe_rel_sd": self.probe_rel_sd,
            "n_fatigue_probes": n_fat,
            "n_recovery_probes": int(t.size - n_fat),
            "hold_over_tau_F": p.hold_s / self.curves.tau_F_s,
            "rest_over_tau_R": p.rest_s / self.curves.tau_R_s,
            "max_effort": float(u.max()),
        }


#: Features of the family: hold lengths, duty cycles, probe spacings, rests, probe sds.
FAMILY_HOLDS_S = (30.0, 60.0, 120.0, 180.0, 300.0)
FAMILY_DUTIES = (None, (10.0, 5.0), (5.0, 5.0), (20.0, 10.0))
FAMILY_SPACINGS_S = (5.0, 10.0, 20.0, 30.0)
FAMILY_RESTS_S = (120.0, 300.0, 600.0, 780.0, 1200.0)
FAMILY_SDS = (0.02, 0.05, 0.10)


def truth_distribution(rng: RNGLike = None) -> tuple[FatigueCurves, float]:
    r"""True parameters drawn independently of the inference prior.

    ``c_inf`` uniform on (0.05, 0.6); ``tau_F_s`` log-uniform on 30-300 s;
    ``tau_R_s`` log-uniform on 30-900 s; ``(b0_s, b1)`` a published joint's power law
    (:data:`~bayesmuscle.fatigue.capacity.ENDURANCE_POWER_LAW`) with ``b0_s`` times a
    log-uniform factor 0.7-1.4 and ``b1`` times 0.85-1.15; ``Pi_T_max`` log-uniform on
    1-8.
    """
    g = as_generator(rng)
    joint = list(ENDURANCE_POWER_LAW)[int(g.integers(len(ENDURANCE_POWER_LAW)))]
    b0, b1 = ENDURANCE_POWER_LAW[joint]
    curves = FatigueCurves(
        c_inf=float(g.uniform(0.05, 0.6)),
        tau_F_s=float(math.exp(g.uniform(math.log(30.0), math.log(300.0)))),
        tau_R_s=float(math.exp(g.uniform(math.log(30.0), math.log(900.0)))),
        b0_s=float(b0 * math.exp(g.uniform(math.log(0.7), math.log(1.4)))),
        b1=float(b1 * g.uniform(0.85, 1.15)),
    )
    return curves, float(math.exp(g.uniform(0.0, math.log(8.0))))


def simulate_family(
    n: int,
    rng: RNGLike = None,
    *,
    endurance_scatter: float = 0.08,
    sd_of: str = "truth",
) -> list[SimulatedProtocol]:
    """``n`` protocols, features uniform over the family, truth from :func:`truth_distribution`.

    Each has four fresh holds to failure at loads drawn from 0.2-0.9 with
    log-normal scatter ``endurance_scatter`` (8 %).

    Parameters
    ----------
    n : int
    rng : numpy.random.Generator, int or None
    endurance_scatter : float, default 0.08
    sd_of : {"truth", "observed"}
        As in :func:`simulate_series`.

    Returns
    -------
    list of SimulatedProtocol
    """
    g = as_generator(rng)
    out = []
    for _ in range(int(n)):
        duty = FAMILY_DUTIES[int(g.integers(len(FAMILY_DUTIES)))]
        proto = Protocol(
            hold_s=float(g.choice(FAMILY_HOLDS_S)),
            probe_interval_s=float(g.choice(FAMILY_SPACINGS_S)),
            rest_s=float(g.choice(FAMILY_RESTS_S)),
            duty_on_s=None if duty is None else duty[0],
            duty_off_s=None if duty is None else duty[1],
        )
        sd = float(g.choice(FAMILY_SDS))
        curves, pi_max = truth_distribution(g)
        series = simulate_series(proto, curves, pi_max, probe_rel_sd=sd, sd_of=sd_of, rng=g)
        loads = np.sort(g.uniform(0.2, 0.9, 4))
        trials = simulate_endurance_trials(curves, loads, scatter=endurance_scatter, rng=g)
        out.append(SimulatedProtocol(proto, sd, curves, pi_max, series, trials))
    return out
