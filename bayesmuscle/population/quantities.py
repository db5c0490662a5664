r"""The quantities a study reports: names, units, labels and what their change means.

One vocabulary (the export's and the posteriors' names): ``F_hz`` (damped frequency
[Hz]), ``S_n_per_m`` (dynamic stiffness [N/m]), ``D`` (logarithmic decrement,
dimensionless), ``R_ms`` (stress-relaxation time [ms]), ``C`` (creep, the Deborah
number, dimensionless) are *condition* quantities: each condition has a value, and
the effect of a load is ``loaded - reference`` with ratio ``loaded / reference``.

``Pi_T`` and ``r_alpha`` are *pair* quantities: defined by a reference/loaded pair
already. ``Pi_T`` is 0 in the reference state, so its effect is ``Pi_T`` itself and
its ratio ``1 + Pi_T = omega_n^2 / omega_0^2`` (the squared natural-frequency ratio
loaded/reference, docs/physics.md sec. 2); ``r_alpha`` is the decay-rate ratio
loaded/reference, so its effect is ``r_alpha - 1`` (relative change of the decay
rate) and its ratio ``r_alpha``.

Every figure and table takes its axis labels from :func:`axis_label`, so units and
symbols are the same across the package.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "CONDITION_QUANTITIES",
    "PAIR_QUANTITIES",
    "QUANTITIES",
    "Quantity",
    "axis_label",
    "posterior_columns",
    "quantity",
]


class Quantity(NamedTuple):
    """What a quantity is called and how its change is defined.

    Attributes
    ----------
    name : str
        The vocabulary name (``"F_hz"``).
    symbol : str
        Short symbol for labels and sentences (``"F"``).
    unit : str
        Unit (``"Hz"``); ``""`` for dimensionless.
    kind : {"condition", "pair", "state"}
        ``"state"``: a value of the reference state (``Pi_d``), not an effect.
    null : float
        The value of a pair quantity meaning "no change" (0 for a condition quantity's
        difference).
    ratio_offset : float
        The ratio of a pair quantity is ``ratio_offset + value`` (``1 + Pi_T``;
        ``0 + r_alpha``).
    description : str
        One line for tables and reports.
    digits : int
        Decimals when a value is written in words or tables.
    """

    name: str
    symbol: str
    unit: str
    kind: str
    null: float
    ratio_offset: float
    description: str
    digits: int = 2

    @property
    def change_symbol(self) -> str:
        """The symbol of the effect: ``"ΔF"``, ``"Π_T"``, ``"r_α − 1"``."""
        if self.kind == "condition":
            return f"Δ{self.symbol}"
        return self.symbol if self.null == 0 else f"{self.symbol} − {self.null:g}"

    @property
    def change_definition(self) -> str:
        """What ``mean_change`` and ``ratio`` mean for this quantity."""
        s = self.symbol
        if self.kind == "condition":
            return f"change = {s}(loaded) - {s}(reference); ratio = {s}(loaded) / {s}(reference)"
        if self.null == 0:
            return (
                f"change = {s} (0 in the reference state); ratio = 1 + {s} "
                "(squared natural-frequency ratio loaded/reference)"
            )
        return f"change = {s} - 1 (relative change of the decay rate); ratio = {s}"

    def format(self, value: float, digits: int | None = None) -> str:
        """``"1.9 Hz"`` (:attr:`digits` decimals by default); no unit when dimensionless."""
        d = self.digits if digits is None else digits
        return f"{value:.{d}f} {self.unit}".rstrip()


QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity("F_hz", "F", "Hz", "condition", 0.0, 0.0, "oscillation frequency (tone)", 1),
        Quantity("S_n_per_m", "S", "N/m", "condition", 0.0, 0.0, "dynamic stiffness", 0),
        Quantity("D", "D", "", "condition", 0.0, 0.0, "logarithmic decrement (elasticity)", 2),
        Quantity("R_ms", "R", "ms", "condition", 0.0, 0.0, "stress-relaxation time", 1),
        Quantity("C", "C", "", "condition", 0.0, 0.0, "creep (Deborah number)", 2),
        Quantity("Pi_T", "Π_T", "", "pair", 0.0, 1.0, "tension complex of the loaded state", 2),
        Quantity("r_alpha", "r_α", "", "pair", 1.0, 0.0, "decay-rate ratio loaded/reference", 2),
        Quantity("Pi_d", "Π_d", "", "state", 0.0, 0.0, "damping complex of the relaxed state", 3),
    )
}
CONDITION_QUANTITIES = tuple(k for k, q in QUANTITIES.items() if q.kind == "condition")
PAIR_QUANTITIES = tuple(k for k, q in QUANTITIES.items() if q.kind == "pair")


def quantity(name: str) -> Quantity:
    """The :class:`Quantity` of a vocabulary name; ``ValueError`` naming the known ones."""
    try:
        return QUANTITIES[name]
    except KeyError:
        raise ValueError(f"unknown quantity {name!r}; known: {', '.join(QUANTITIES)}") from None


def posterior_columns(name: str) -> tuple[str, str]:
    """The table columns holding a quantity's posterior mean and sd.

    Condition quantities: ``{q}_posterior_mean``/``_sd`` of the conditions table
    (``{q}_mean``/``_sd`` there are the taps' own mean and sd); pair quantities:
    ``{q}_mean``/``_sd`` of the pairs table.
    """
    if quantity(name).kind == "condition":
        return f"{name}_posterior_mean", f"{name}_posterior_sd"
    return f"{name}_mean", f"{name}_sd"


def axis_label(name: str, what: str = "value") -> str:
    """An axis label with the unit: ``"F [Hz]"``, ``"ΔF [Hz]"``, ``"D (dimensionless)"``.

    Parameters
    ----------
    name : str
        A quantity name (:data:`QUANTITIES`), or any other text used as is.
    what : {"value", "change", "ratio", "asymmetry"}
        The value itself, its change (loaded - reference), the ratio, or the
        symmetry index [%].
    """
    q = QUANTITIES.get(name)
    symbol = q.symbol if q else name
    unit = q.unit if q else ""
    if what == "ratio":
        return f"{symbol} ratio loaded/reference (dimensionless)"
    if what == "asymmetry":
        return f"symmetry index of {symbol}, (L − R)/mean [%]"
    if what == "change":
        symbol = q.change_symbol if q else f"Δ{name}"
    elif what != "value":
        raise ValueError("what must be 'value', 'change', 'ratio' or 'asymmetry'")
    return f"{symbol} [{unit}]" if unit else f"{symbol} (dimensionless)"
