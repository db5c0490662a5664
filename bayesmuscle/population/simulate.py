"""Simulated cohorts written as a device export: known population effects and asymmetry.

:func:`simulate_cohort_export` writes a CSV in the bundled export's format (its
columns, decimal commas, dates day-first, taps rounded to the device's resolution)
so that a study can be checked end to end -- reading, pairing, population model,
command line -- against a known truth:

* per subject a reference value of each quantity, drawn from
  ``N(reference_mean, reference_sd)``;
* per subject and side a true change ``mu + tau * e`` (``e`` standard normal), the
  same on every level;
* per subject a symmetry index of F, ``SI ~ N(si_mean, si_sd)`` [%]: the left value
  is scaled by ``1 + SI/200``, the right by ``1 - SI/200`` (so ``200 (L - R)/(L + R)``
  is the SI exactly);
* taps of a condition ``N(value, tap_sd)``, rounded to the export's decimals.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from typing import Any, NamedTuple

from .._random import RNGLike, as_generator

__all__ = ["EXPORT_HEADER", "TRUTH", "QuantityTruth", "simulate_cohort_export"]

#: The columns of the device export (as the bundled one).
EXPORT_HEADER = (
    "Measurement ID",
    "Measurement time",
    "Iteration",
    "Subject ID",
    "Subject",
    "Gender",
    "Height",
    "Weight",
    "BMI",
    "Dominant side",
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
    "Year",
    "Month",
    "Week",
    "Weekday",
    "Period",
)


class QuantityTruth(NamedTuple):
    """The truth of one quantity: reference level, population change, scatter.

    Attributes
    ----------
    reference_mean, reference_sd : float
        Between-subject distribution of the reference value (unit of the quantity).
    mu, tau : float
        Population mean and between-subject sd of the change loaded - reference.
    tap_sd : float
        Tap-to-tap sd within a condition.
    decimals : int
        Decimals the export writes.
    """

    reference_mean: float
    reference_sd: float
    mu: float
    tau: float
    tap_sd: float
    decimals: int


#: Default truth, near the bundled export's lumbar fascia prone -> sitting.
TRUTH: Mapping[str, QuantityTruth] = {
    "F_hz": QuantityTruth(14.0, 2.0, 6.5, 3.0, 0.3, 1),
    "S_n_per_m": QuantityTruth(300.0, 50.0, 300.0, 150.0, 10.0, 0),
    "D": QuantityTruth(1.3, 0.12, -0.25, 0.15, 0.05, 2),
}
_COLUMN = {"F_hz": "Frequency", "S_n_per_m": "Stiffness", "D": "Decrement"}


def _cell(x: float, decimals: int) -> str:
    return f"{x:.{decimals}f}".replace(".", ",")


def simulate_cohort_export(
    path: str | os.PathLike[str],
    n_subjects: int,
    *,
    truth: Mapping[str, QuantityTruth] = TRUTH,
    levels: tuple[tuple[str, str], ...] = (("F. TLB Prone L2-3", "F. TLB Sit. L2-3"),),
    sides: tuple[str, ...] = ("Left", "Right"),
    taps: int = 8,
    si_mean: float = 0.0,
    si_sd: float = 4.0,
    date: str = "19/03/2026",
    rng: RNGLike = None,
) -> dict[str, Any]:
    """Write a simulated cohort as a device export CSV; return the truth.

    Parameters
    ----------
    path : str or path-like
        The CSV to write.
    n_subjects : int
    truth : mapping of quantity to QuantityTruth
        ``F_hz``, ``S_n_per_m`` and/or ``D`` (module docstring).
    levels : tuple of (reference Pattern, loaded Pattern)
        The site pairs (each subject measured at every level and side).
    sides : tuple of str
    taps : int
        Taps per condition (one multiscan).
    si_mean, si_sd : float
        Distribution of each subject's symmetry index of F [%].
    date : str
        The measurement date as the export writes it (day first).
    rng : numpy.random.Generator, int or None

    Returns
    -------
    dict
        ``{"change": {(quantity, side, subject): true change}, "si": {subject: SI %},
        "subjects": [...]}``.
    """
    gen = as_generator(rng)
    out: dict[str, Any] = {"change": {}, "si": {}, "subjects": []}
    rows = []
    for i in range(n_subjects):
        subject = f"S{i + 1:02d}"
        out["subjects"].append(subject)
        gender = "Male" if i % 2 else "Female"
        height, weight = gen.normal(172, 8), gen.normal(68, 9)
        si = si_mean + si_sd * gen.standard_normal()
        out["si"][subject] = si
        ref = {
            q: t.reference_mean + t.reference_sd * gen.standard_normal() for q, t in truth.items()
        }
        for side in sides:
            delta = {q: t.mu + t.tau * gen.standard_normal() for q, t in truth.items()}
            for q in truth:
                out["change"][(q, side, subject)] = delta[q]
            factor = 1 + si / 200 if side == "Left" else 1 - si / 200
            for reference, loaded in levels:
                for pattern, loaded_ in ((reference, False), (loaded, True)):
                    value = {q: ref[q] + (delta[q] if loaded_ else 0.0) for q in truth}
                    if "F_hz" in value:
                        value["F_hz"] *= factor
                    for it in range(taps, 0, -1):
                        cells = {
                            q: _cell(value[q] + t.tap_sd * gen.standard_normal(), t.decimals)
                            for q, t in truth.items()
                        }
                        rows.append(
                            [
                                "1",
                                date,
                                str(it),
                                "",
                                subject,
                                gender,
                                f"{height:.0f}",
                                f"{weight:.0f}",
                                _cell(weight / (height / 100) ** 2, 1),
                                "Right",
                                pattern,
                                "Lumbar Fascia",
                                "Central",
                                "Lying",
                                side,
                                "Relaxed",
                                cells.get("F_hz", ""),
                                cells.get("S_n_per_m", ""),
                                cells.get("D", ""),
                                _cell(gen.normal(18, 1), 1),
                                _cell(gen.normal(1.1, 0.05), 2),
                                "13",
                                "2026",
                                "3",
                                "11",
                                "1",
                                "Day",
                            ]
                        )
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(EXPORT_HEADER)
        w.writerows(rows)
    return out
