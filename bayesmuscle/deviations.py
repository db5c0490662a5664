r"""Deviations from the one-mode model that real taps show, for the simulator.

The toolkit's base model is one damped sinusoid in white noise. Real myotonometry
deviates from it in five ways (docs/physics.md section 7), each described here by its
physical parameters so that the truth of a simulated muscle stays the paper's
:math:`\Pi_d = d / (2\sqrt{Mk})` and :math:`\Pi_T = K_T / k`:

* **third mode** -- the centre tap also excites mode 3, at
  :math:`\omega_3^2/\omega_1^2 = (1 + 9\Pi_T)/(1 + \Pi_T)` with the same decay rate;
  relaxed it coincides with mode 1, tensed it carries a few to 15 % of mode 1's
  amplitude;
* **exact layer** -- the three-element layer itself instead of its small-``B``
  expansion (8), with ``M`` and ``d`` the physical ones (the simulator's
  ``layer_time_constant_s``), ``B`` up to ``0.3 / omega_n0``;
* **AR(1) noise** -- coloured accelerometer noise of lag-1 correlation ``rho``;
* **creep** -- a slow baseline change after the tap, 1-5 % of the peak with a time
  constant of 50-300 ms;
* **spoiled tap** -- one tap of a multiscan: a spike burst, a probe that jumps off
  mid-oscillation, or a tap placed elsewhere (clearly different damping).

:class:`Spoil` describes one spoiled tap; :class:`Deviations` a muscle's whole set,
with :meth:`Deviations.draw` drawing a random mix (the benchmark's muscles). The
simulator (:func:`bayesmuscle.simulate.simulate_muscle`, ``deviations=``) applies them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

from ._random import RNGLike, as_generator
from .model import MuscleState
from .recording import DEFAULT_TAP_DURATION_S

__all__ = [
    "DEVIATION_KINDS",
    "SPOIL_KINDS",
    "Deviations",
    "Spoil",
]

SpoilKind = Literal["spike_burst", "probe_jump_off", "elsewhere"]
#: The ways one tap of a multiscan is spoiled.
SPOIL_KINDS: tuple[str, ...] = ("spike_burst", "probe_jump_off", "elsewhere")
#: Labels of the deviations a :class:`Deviations` may contain (see ``labels``).
DEVIATION_KINDS: tuple[str, ...] = ("mode3", "layer", "ar1", "creep", "spoiled")


@dataclass(frozen=True)
class Spoil:
    """One spoiled tap.

    Parameters
    ----------
    kind : {"spike_burst", "probe_jump_off", "elsewhere"}
        ``spike_burst``: ``n_spikes`` single-sample spikes at random times in
        ``[time_s, time_s + burst_duration_s]``, each of random sign and a height
        uniform in ``[0.5, 1] x amplitude_fraction`` of the tap's peak
        acceleration. ``probe_jump_off``: from ``time_s`` on the probe has left the
        skin: the tissue's oscillation is no longer recorded, the baseline steps by
        ``-amplitude_fraction`` of the peak (the pre-load is lost) and the noise
        goes on. ``elsewhere``: the tap is placed on other tissue, whose damping
        ratio is ``damping_factor`` times the muscle's and natural frequency
        ``frequency_factor`` times (applied by the multiscan simulator).
    tap_index : int, default 0
        Which tap of its multiscan is spoiled (0-based; multiscan level).
    time_s : float, default 0.06
        Onset of the burst or of the jump-off, from the tap's onset [s].
    amplitude_fraction : float, default 0.5
        Spike height or baseline step relative to the tap's peak |acceleration|.
    n_spikes : int, default 6
    burst_duration_s : float, default 0.004
        Length of the spike burst [s].
    damping_factor, frequency_factor : float, default 2.0, 1.0
        Of the tap placed elsewhere (dimensionless).
    """

    kind: SpoilKind
    tap_index: int = 0
    time_s: float = 0.06
    amplitude_fraction: float = 0.5
    n_spikes: int = 6
    burst_duration_s: float = 0.004
    damping_factor: float = 2.0
    frequency_factor: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in SPOIL_KINDS:
            raise ValueError(f"kind must be one of {', '.join(SPOIL_KINDS)}, got {self.kind!r}")
        if self.tap_index < 0:
            raise ValueError("tap_index must be >= 0")
        for name in ("time_s", "burst_duration_s", "damping_factor", "frequency_factor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive")
        if not (math.isfinite(self.amplitude_fraction) and self.amplitude_fraction >= 0):
            raise ValueError("amplitude_fraction must be >= 0")
        if self.n_spikes < 1:
            raise ValueError("n_spikes must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        return asdict(self)

    @classmethod
    def draw(
        cls,
        rng: RNGLike = None,
        *,
        k: int = 8,
        period_s: float = 1.0 / 15.0,
        kind: SpoilKind | None = None,
    ) -> Spoil:
        """A random spoiled tap of a ``k``-tap multiscan (:meth:`Deviations.draw`).

        Parameters
        ----------
        rng : numpy.random.Generator, int or None
        k : int, default 8
            Taps in the multiscan (the spoiled one is uniform among them).
        period_s : float, default 1/15
            Damped period of the relaxed muscle [s] (times the jump-off).
        kind : str, optional
            Of :data:`SPOIL_KINDS`; default: drawn uniformly.

        Returns
        -------
        Spoil
        """
        if k < 1 or not period_s > 0:
            raise ValueError("k must be >= 1 and period_s positive")
        gen = as_generator(rng)
        if kind is None:
            kind = SPOIL_KINDS[int(gen.integers(len(SPOIL_KINDS)))]  # type: ignore[assignment]
        elif kind not in SPOIL_KINDS:
            raise ValueError(f"kind must be one of {', '.join(SPOIL_KINDS)}, got {kind!r}")
        index = int(gen.integers(k))
        if kind == "spike_burst":
            return cls(
                kind,
                index,
                time_s=float(gen.uniform(0.03, 0.2)),
                amplitude_fraction=float(gen.uniform(0.3, 1.0)),
                n_spikes=int(gen.integers(3, 10)),
            )
        if kind == "probe_jump_off":
            return cls(
                kind,
                index,
                time_s=DEFAULT_TAP_DURATION_S + float(gen.uniform(1.0, 2.5)) * period_s,
                amplitude_fraction=float(gen.uniform(0.05, 0.3)),
            )
        factor = gen.uniform(1.8, 2.6) if gen.random() < 0.5 else gen.uniform(0.35, 0.55)
        return cls(
            "elsewhere",
            index,
            damping_factor=float(factor),
            frequency_factor=float(gen.uniform(0.85, 1.15)),
        )


@dataclass(frozen=True)
class Deviations:
    r"""A muscle's deviations from the one-mode model (module docstring).

    Parameters
    ----------
    third_mode_fraction : float, default 0
        Peak free-oscillation acceleration of the tensed state's mode 3 relative to
        mode 1's (0: no third mode). Relaxed, mode 3 coincides with mode 1 and is
        not simulated separately.
    layer_time_constant_s : float, optional
        ``B`` of the exact three-element layer [s] (``None``: the expansion (8)).
        The muscle's ``M`` and ``d`` are the physical ones, so ``Pi_d`` and ``Pi_T``
        of its :class:`~bayesmuscle.model.MuscleState` stay the truth.
    noise_ar1_rho : float, default 0
        Lag-1 correlation of the AR(1) noise, in [0, 1); the SNR refers to the
        noise's marginal variance.
    creep_fraction : float, default 0
        Baseline change after the tap, relative to the tap's peak |acceleration|
        (signed).
    creep_time_constant_s : float, default 0.1
        Time constant of the creep [s].
    spoil_relaxed, spoil_tensed : Spoil, optional
        The spoiled tap of each multiscan.
    """

    third_mode_fraction: float = 0.0
    layer_time_constant_s: float | None = None
    noise_ar1_rho: float = 0.0
    creep_fraction: float = 0.0
    creep_time_constant_s: float = 0.1
    spoil_relaxed: Spoil | None = None
    spoil_tensed: Spoil | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.third_mode_fraction) and self.third_mode_fraction >= 0):
            raise ValueError("third_mode_fraction must be >= 0")
        B = self.layer_time_constant_s
        if B is not None and not (math.isfinite(B) and B > 0):
            raise ValueError("layer_time_constant_s must be positive")
        if not (0.0 <= self.noise_ar1_rho < 1.0):
            raise ValueError("noise_ar1_rho must lie in [0, 1)")
        if not math.isfinite(self.creep_fraction):
            raise ValueError("creep_fraction must be finite")
        if not (math.isfinite(self.creep_time_constant_s) and self.creep_time_constant_s > 0):
            raise ValueError("creep_time_constant_s must be positive")

    @property
    def labels(self) -> tuple[str, ...]:
        """The deviations present, from :data:`DEVIATION_KINDS` (empty: clean)."""
        out = []
        if self.third_mode_fraction > 0:
            out.append("mode3")
        if self.layer_time_constant_s is not None:
            out.append("layer")
        if self.noise_ar1_rho > 0:
            out.append("ar1")
        if self.creep_fraction != 0:
            out.append("creep")
        if self.spoil_relaxed is not None or self.spoil_tensed is not None:
            out.append("spoiled")
        return tuple(out)

    def spoil(self, tensed: bool) -> Spoil | None:
        """The spoiled tap of the tensed (or relaxed) multiscan."""
        return self.spoil_tensed if tensed else self.spoil_relaxed

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (with ``labels``)."""
        d = asdict(self)
        d["labels"] = list(self.labels)
        return d

    @classmethod
    def draw(
        cls,
        state: MuscleState,
        rng: RNGLike = None,
        *,
        probability: float = 0.5,
        k_relaxed: int = 8,
        k_tensed: int = 8,
        require_one: bool = True,
    ) -> Deviations:
        r"""A random mix of deviations for a muscle (the benchmark's draw).

        Each deviation is present independently with ``probability`` (with
        ``require_one``, a muscle that drew none gets one at random). Present
        deviations have: mode-3 fraction ~ U(0.03, 0.15); ``B = u / \omega_{n0}``,
        ``u ~ U(0.05, 0.3)``; AR(1) ``rho ~ U(0.3, 0.85)``; creep ``|fraction| ~
        U(0.01, 0.05)`` of random sign, time constant ~ U(50, 300) ms; one spoiled
        tap per multiscan, its kind uniform over :data:`SPOIL_KINDS`, at a random tap
        (spike burst at 30-200 ms, 0.3-1 x the peak; jump-off 1-2.5 relaxed periods
        after the tap, step 0.05-0.3 x the peak; placed elsewhere with damping x
        U(1.8, 2.6) or x U(0.35, 0.55) and frequency x U(0.85, 1.15)).

        Parameters
        ----------
        state : MuscleState
            The muscle (``B`` is scaled to its relaxed natural frequency).
        rng : numpy.random.Generator, int or None
        probability : float, default 0.5
            Of each deviation.
        k_relaxed, k_tensed : int, default 8
            Taps per multiscan (for the spoiled tap's index).
        require_one : bool, default True
            At least one deviation per muscle.

        Returns
        -------
        Deviations
        """
        if not (0.0 <= probability <= 1.0):
            raise ValueError("probability must lie in [0, 1]")
        gen = as_generator(rng)
        on = gen.random(len(DEVIATION_KINDS)) < probability
        if require_one and not on.any():
            on[gen.integers(len(DEVIATION_KINDS))] = True
        present = dict(zip(DEVIATION_KINDS, on, strict=True))
        omega_0 = state.relaxed.omega_n_rad_s
        kw: dict[str, Any] = {}
        if present["mode3"]:
            kw["third_mode_fraction"] = float(gen.uniform(0.03, 0.15))
        if present["layer"]:
            kw["layer_time_constant_s"] = float(gen.uniform(0.05, 0.3)) / omega_0
        if present["ar1"]:
            kw["noise_ar1_rho"] = float(gen.uniform(0.3, 0.85))
        if present["creep"]:
            sign = 1.0 if gen.random() < 0.5 else -1.0
            kw["creep_fraction"] = sign * float(gen.uniform(0.01, 0.05))
            kw["creep_time_constant_s"] = float(gen.uniform(0.05, 0.3))
        if present["spoiled"]:
            period_s = 1.0 / state.f0_hz
            for key, k in (("spoil_relaxed", k_relaxed), ("spoil_tensed", k_tensed)):
                if k > 0:
                    kw[key] = Spoil.draw(gen, k=k, period_s=period_s)
        return cls(**kw)
