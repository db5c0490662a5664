r"""Left against Right: the symmetry index per subject, in the cohort, and against a band.

Definition
    :math:`SI = (L - R) / ((L + R)/2) \times 100\ \%`, the difference of the left and
    right values relative to their mean (positive: left higher). It is symmetric in
    the two sides up to the sign, bounded by :math:`\pm 200\ \%`, and free of the unit.

Per subject
    The posterior of a subject's SI comes from the two sides' posteriors (each
    condition's mean and sd, taken as independent normals): :data:`N_DRAWS` draws of
    ``(L, R)`` give SI draws, summarised by the mean, sd and 95 % HDI.

Population
    The subjects' SI means and sds feed
    :func:`~bayesmuscle.population.hierarchical.fit_population`: the population
    asymmetry (mean SI), the between-subject sd of the true SI and shrunken subjects.

Normal band
    A subject is *within* the band when its 95 % HDI lies inside
    :math:`\pm b`, *outside* when the HDI lies wholly beyond it, and *uncertain*
    otherwise; ``p_outside_band`` is :math:`P(|SI| > b)`. The default
    :data:`BAND_PERCENT` = 10 % follows the limb-symmetry convention of sports
    medicine, where a side difference above 10 % (a limb symmetry index below 90 %)
    is called asymmetric (e.g. the return-to-sport criteria of Grindem et al., *Br. J.
    Sports Med.* 50:804, 2016); it is also about the size of myotonometry's
    between-day measurement error (MDC of F 0.8-2.2 Hz on F of about 12-20 Hz,
    docs/physics.md sec. 8), so a smaller side difference in one
    measurement is not distinguishable from noise. It is a parameter: set the
    band of the site and population at hand.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from .._random import RNGLike, as_generator, base_seed, labelled_seed
from ..errors import InputError
from ..inference.sampling import Summary, summarize
from .cohort import DATE_COLUMN, side_letter
from .hierarchical import (
    MIN_SUBJECTS,
    ClassicalResult,
    PopulationFit,
    classical_one_sample,
    fit_population,
)
from .quantities import CONDITION_QUANTITIES, posterior_columns, quantity

__all__ = [
    "BAND_PERCENT",
    "FLAGS",
    "SI_DEFINITION",
    "AsymmetryResult",
    "AsymmetryRow",
    "SubjectAsymmetry",
    "asymmetry",
    "flag_band",
    "symmetry_index_draws",
]

SI_DEFINITION = "SI = (L - R) / ((L + R) / 2) x 100 %"
#: Default normal band of |SI| [%] (module docstring).
BAND_PERCENT = 10.0
#: Draws of each subject's (L, R) for its SI posterior.
N_DRAWS = 4000
FLAGS = ("within", "outside", "uncertain")
#: What identifies a site across subjects for the asymmetry (Side is what is paired).
SITE_KEYS = ("object", "location", "state", "pattern")


def symmetry_index_draws(
    left_mean, left_sd, right_mean, right_sd, *, n_draws: int = N_DRAWS, rng: RNGLike = None
) -> np.ndarray:
    r"""Draws of :math:`SI = 200 (L - R)/(L + R)` [%] from normal posteriors of L and R.

    Parameters
    ----------
    left_mean, left_sd, right_mean, right_sd : array_like
        Each subject's posterior mean and sd of the left and right values (same unit).
    n_draws : int
    rng : numpy.random.Generator, int or None

    Returns
    -------
    numpy.ndarray
        Shape ``(n_draws, n_subjects)`` [%].
    """
    gen = as_generator(rng)
    lm, ls, rm, rs = (
        np.atleast_1d(np.asarray(a, dtype=float))
        for a in (left_mean, left_sd, right_mean, right_sd)
    )
    if not (lm.shape == ls.shape == rm.shape == rs.shape):
        raise ValueError("left and right means and sds must have the same shape")
    L = lm + ls * gen.standard_normal((n_draws, lm.size))
    R = rm + rs * gen.standard_normal((n_draws, lm.size))
    with np.errstate(divide="ignore", invalid="ignore"):
        si = 200.0 * (L - R) / (L + R)
    return si


def flag_band(summary: Summary, band_percent: float) -> str:
    """``"within"``, ``"outside"`` or ``"uncertain"``: the SI's 95 % HDI against ``±band``."""
    if -band_percent <= summary.hdi_low and summary.hdi_high <= band_percent:
        return "within"
    if summary.hdi_low > band_percent or summary.hdi_high < -band_percent:
        return "outside"
    return "uncertain"


class SubjectAsymmetry(NamedTuple):
    """One subject's SI at a site: posterior, probability beyond the band, flag."""

    subject: str
    date: str
    left_mean: float
    right_mean: float
    si: Summary
    p_outside_band: float
    flag: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (SI as a SUMMARY)."""
        return {
            "subject": self.subject,
            "date": self.date,
            "left_mean": self.left_mean,
            "right_mean": self.right_mean,
            "si": self.si.to_dict(),
            "p_outside_band": self.p_outside_band,
            "flag": self.flag,
        }


class AsymmetryRow(NamedTuple):
    """The asymmetry of one site and quantity across the cohort.

    Attributes
    ----------
    keys : dict
        ``object``, ``location``, ``state``, ``pattern``.
    quantity : str
    band_percent : float
    subjects : tuple of SubjectAsymmetry
    population : PopulationFit
        Hierarchical model of the SIs [%].
    classical : ClassicalResult
        One-sample t analysis of the subjects' SI means.
    """

    keys: dict
    quantity: str
    band_percent: float
    subjects: tuple[SubjectAsymmetry, ...]
    population: PopulationFit
    classical: ClassicalResult

    def to_dict(self) -> dict[str, Any]:
        """The JSON row of the ``"asymmetry"`` list."""
        pop = self.population.to_dict()
        shrunk = {s["subject"]: s["shrunken"] for s in pop["subjects"]}
        counts = {f: sum(s.flag == f for s in self.subjects) for f in FLAGS}
        return {
            **self.keys,
            "quantity": self.quantity,
            "definition": SI_DEFINITION,
            "band_percent": self.band_percent,
            "population_si": pop["mean"],
            "between_subject_sd": pop["between_subject_sd"],
            "p_left_higher": pop["p_increase"],
            "n_subjects": pop["n_subjects"],
            "tails": pop["tails"],
            "flags": counts,
            "classical": self.classical.to_dict(),
            "subjects": [{**s.to_dict(), "shrunken": shrunk[s.subject]} for s in self.subjects],
        }


class AsymmetryResult(NamedTuple):
    """Asymmetry rows of an export, and the sites left out (with ``reason``)."""

    rows: tuple[AsymmetryRow, ...]
    skipped: tuple[dict, ...]

    def to_dict(self) -> list[dict[str, Any]]:
        """The ``"asymmetry"`` list of the JSON output."""
        return [r.to_dict() for r in self.rows]


def _sides(conditions):
    """``{(site key, subject): {"L": row, "R": row, "date": date}}``, first date per subject."""
    df = conditions.copy()
    for col in (*SITE_KEYS, "subject", "side"):
        df[col] = df[col].fillna("").astype(str) if col in df else ""
    if DATE_COLUMN not in df:
        df[DATE_COLUMN] = ""
    df[DATE_COLUMN] = df[DATE_COLUMN].fillna("").astype(str)
    out: dict[tuple, dict] = {}
    for (date, *key), g in df.groupby([DATE_COLUMN, *SITE_KEYS, "subject"], sort=True):
        sides = {side_letter(s): r for s, r in zip(g["side"], g.to_dict("records"), strict=True)}
        if "L" not in sides or "R" not in sides:
            continue
        site, subject = tuple(key[:-1]), key[-1]
        out.setdefault((site, subject), {"L": sides["L"], "R": sides["R"], "date": date})
    return out


def asymmetry(
    conditions,
    *,
    quantities: Sequence[str] | None = None,
    band_percent: float = BAND_PERCENT,
    tails: Literal["normal", "student"] = "normal",
    nu: float = 4.0,
    n_draws: int = N_DRAWS,
    rng: RNGLike = None,
) -> AsymmetryResult:
    """Left against Right of the same subject, site and date, per site and quantity.

    Parameters
    ----------
    conditions : pandas.DataFrame
        Condition posteriors (``subject``, ``side``, the site columns
        :data:`SITE_KEYS`, optionally :data:`DATE_COLUMN`, ``{q}_posterior_mean``/``_sd``),
        e.g. :func:`~bayesmuscle.population.cohort.condition_summaries`.
    quantities : sequence of str, optional
        Default: every condition quantity with columns in the table.
    band_percent : float, default 10
        Normal band of ``|SI|`` [%] (module docstring).
    tails, nu :
        Between-subject model of the population SI.
    n_draws : int
    rng : numpy.random.Generator, int or None

    Returns
    -------
    AsymmetryResult
        A subject measured on several dates counts once (its first date).
    """
    if not (math.isfinite(band_percent) and band_percent > 0):
        raise InputError(
            "--band",
            f"the normal band must be a positive percentage, got {band_percent}",
            "give e.g. 10",
        )
    if quantities is None:
        quantities = [q for q in CONDITION_QUANTITIES if posterior_columns(q)[0] in conditions]
    for q in quantities:
        if quantity(q).kind != "condition" or posterior_columns(q)[1] not in conditions:
            raise InputError(
                "asymmetry",
                f"no per-condition posterior of {q}",
                f"use one of {', '.join(CONDITION_QUANTITIES)}",
            )
    pairs = _sides(conditions)
    sites = sorted({site for site, _ in pairs})
    base = base_seed(rng)
    rows, skipped = [], []
    for site in sites:
        keys = dict(zip(SITE_KEYS, site, strict=True))
        subjects = sorted(subj for s, subj in pairs if s == site)
        for q in quantities:
            rec = [pairs[(site, s)] for s in subjects]
            vals = np.array(
                [
                    [
                        r["L"][posterior_columns(q)[0]],
                        r["L"][posterior_columns(q)[1]],
                        r["R"][posterior_columns(q)[0]],
                        r["R"][posterior_columns(q)[1]],
                    ]
                    for r in rec
                ],
                dtype=float,
            )
            ok = np.isfinite(vals).all(axis=1) & (vals[:, 0] > 0) & (vals[:, 2] > 0)
            names = [s for s, k in zip(subjects, ok, strict=True) if k]
            if len(names) < MIN_SUBJECTS:
                skipped.append(
                    {
                        **keys,
                        "quantity": q,
                        "n_subjects": len(names),
                        "reason": f"fewer than {MIN_SUBJECTS} subjects with both sides",
                    }
                )
                continue
            gen = as_generator(labelled_seed(base, "asymmetry", *site, q))
            v = vals[ok]
            draws = symmetry_index_draws(*v.T, n_draws=n_draws, rng=gen)
            subj = []
            for j, name in enumerate(names):
                s = summarize(draws[:, j])
                subj.append(
                    SubjectAsymmetry(
                        name,
                        str(pairs[(site, name)]["date"]),
                        float(v[j, 0]),
                        float(v[j, 2]),
                        s,
                        float(np.mean(np.abs(draws[:, j]) > band_percent)),
                        flag_band(s, band_percent),
                    )
                )
            label = f"asymmetry {keys['pattern'] or keys['state']} {q}"
            pop = fit_population(
                [s.si.mean for s in subj],
                [s.si.sd for s in subj],
                subjects=names,
                tails=tails,
                nu=nu,
                n_draws=n_draws,
                rng=gen,
                source=label,
            )
            classical = classical_one_sample([s.si.mean for s in subj])
            rows.append(AsymmetryRow(keys, q, float(band_percent), tuple(subj), pop, classical))
    return AsymmetryResult(tuple(rows), tuple(skipped))
