r"""Population effects of a condition: from each subject's posteriors to a cohort's answer.

A *site pair* is a reference and a loaded condition of the same site (Object,
Location, Side) -- e.g. Pattern ``"F. TLB Prone L2-3"`` against ``"F. TLB Sit.
L2-3"`` -- measured in many subjects. For every site pair and quantity
(:mod:`~bayesmuscle.population.quantities`) each subject contributes the posterior
mean and sd of its effect,

* condition quantities: :math:`y_i = m_{L,i} - m_{R,i}`, :math:`s_i^2 = s_{L,i}^2 +
  s_{R,i}^2` (the two conditions' posteriors are independent), and on the log scale
  :math:`\log(m_{L,i}/m_{R,i})` with :math:`s^2 = (s_L/m_L)^2 + (s_R/m_R)^2` (delta
  method) for the ratio;
* pair quantities (``Pi_T``, ``r_alpha``): the pair's posterior itself, less its
  null value; the ratio on the log scale of ``1 + Pi_T`` or ``r_alpha``,

and :func:`~bayesmuscle.population.hierarchical.fit_population` gives the population
mean change, the between-subject sd and P(increase); the ratio is the exponential
of the population mean log-ratio (the population's geometric-mean ratio). The
classical paired analysis of the same per-subject estimates (a one-sample t test of
the differences, equal to ``scipy.stats.ttest_rel`` of the two conditions' values)
is reported next to it.

A subject measured on several dates enters once, with its first date (the others
are counted in the row's notes); covariates (Gender, BMI, whether the measured side
is the dominant one) come from the export's own columns (:func:`subject_info`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

import numpy as np

from .._random import RNGLike, as_generator, base_seed, labelled_seed
from ..errors import InputError
from ..inference.sampling import Summary, summarize
from .hierarchical import (
    MIN_SUBJECTS,
    ClassicalResult,
    PopulationFit,
    classical_one_sample,
    fit_population,
)
from .pairing import pairing_error
from .quantities import CONDITION_QUANTITIES, PAIR_QUANTITIES, posterior_columns, quantity

__all__ = [
    "COVARIATES",
    "DATE_COLUMN",
    "GROUP_KEYS",
    "PopulationEffects",
    "PopulationRow",
    "condition_levels",
    "condition_summaries",
    "population_effects",
    "side_letter",
    "subject_info",
]

#: Covariates read from the export's own columns.
COVARIATES = ("gender", "bmi", "dominant_side")
#: The column holding a condition's measurement date (ISO ``YYYY-MM-DD``), if any.
DATE_COLUMN = "date"
#: What identifies a site pair across subjects (one population row per value and quantity).
GROUP_KEYS = (
    "object",
    "location",
    "side",
    "reference_state",
    "reference_pattern",
    "loaded_state",
    "loaded_pattern",
)
#: Plausible BMI [kg/m²]; values outside (e.g. Height and Weight swapped) are not used.
BMI_RANGE = (10.0, 80.0)
#: A standardised residual beyond this marks a subject the normal model does not fit.
OUTLIER_Z = 3.0
#: A Shapiro-Wilk p-value below this says the normal between-subject model does not fit.
SHAPIRO_P = 0.01


def side_letter(side: Any) -> str:
    """``"L"``, ``"R"`` or ``""`` from ``"Left"``, ``"right"``, ``"L"``, ..."""
    text = str(side or "").strip().upper()
    return text[:1] if text[:1] in ("L", "R") else ""


def _number(x: Any) -> float:
    """A number from an export cell (decimal comma allowed); NaN if not a number."""
    try:
        return float(str(x).strip().replace(",", "."))
    except ValueError:
        return math.nan


def subject_info(taps):
    """One row per subject: ``gender``, ``bmi``, ``dominant_side`` (``"L"``/``"R"``).

    Parameters
    ----------
    taps : pandas.DataFrame
        A table from :func:`~bayesmuscle.recording.read_device_export`.

    Returns
    -------
    pandas.DataFrame
        Indexed by subject; the first non-empty value of each column (NaN / ``""``
        where the export has none).
    """
    import pandas as pd

    rows = {}
    for subject, g in taps.groupby("subject", sort=True):

        def first(col, g=g):
            vals = list(g[col].astype(str).str.strip()) if col in g else []
            return next((v for v in vals if v and v.lower() != "nan"), "")

        rows[subject] = {
            "gender": first("gender"),
            "bmi": _number(first("bmi") or "nan"),
            "dominant_side": side_letter(first("dominant_side")),
        }
    return pd.DataFrame.from_dict(rows, orient="index", columns=list(COVARIATES))


def condition_summaries(taps, quantities: Sequence[str] = CONDITION_QUANTITIES):
    r"""Per condition and date, the posterior mean and sd of each device parameter.

    Taps of a condition are taken as normal around the condition's true value with
    unknown scatter (Jeffreys prior), so the posterior of that value is Student-t:
    mean :math:`\bar x`, sd :math:`s/\sqrt n\,\sqrt{(n-1)/(n-3)}` (NaN below 4 taps).

    Parameters
    ----------
    taps : pandas.DataFrame
        From :func:`~bayesmuscle.recording.read_device_export`.
    quantities : sequence of str
        Columns of ``taps`` to summarise.

    Returns
    -------
    pandas.DataFrame
        The condition keys, :data:`DATE_COLUMN`, ``n_taps`` and per quantity the taps'
        ``{q}_mean``, ``{q}_sd`` and the posterior ``{q}_posterior_mean``,
        ``{q}_posterior_sd`` (the names of the export analysis's conditions table).
    """
    import pandas as pd

    from ..export import CONDITION_KEYS

    df = taps.copy()
    for col in CONDITION_KEYS:
        df[col] = df[col].fillna("").astype(str) if col in df else ""
    if DATE_COLUMN not in df:
        t = df["measurement_time"] if "measurement_time" in df else pd.Series(pd.NaT, df.index)
        df[DATE_COLUMN] = t.dt.strftime("%Y-%m-%d").fillna("")
    keys = [*CONDITION_KEYS, DATE_COLUMN]
    rows = []
    for key, g in df.groupby(keys, sort=True):
        row: dict[str, Any] = dict(zip(keys, key, strict=True))
        row["n_taps"] = len(g)
        for q in quantities:
            x = g[q].to_numpy(dtype=float) if q in g else np.zeros(0)
            x = x[np.isfinite(x)]
            n = x.size
            mean = float(x.mean()) if n else math.nan
            sd = float(x.std(ddof=1)) if n >= 2 else math.nan
            row[f"{q}_mean"], row[f"{q}_sd"] = mean, sd
            row[f"{q}_posterior_mean"] = mean
            row[f"{q}_posterior_sd"] = (
                sd / math.sqrt(n) * math.sqrt((n - 1) / (n - 3)) if n >= 4 else math.nan
            )
        rows.append(row)
    return pd.DataFrame(rows)


class PopulationRow(NamedTuple):
    """The population effect of one site pair on one quantity.

    Attributes
    ----------
    keys : dict
        :data:`GROUP_KEYS` values (``side`` as in the export).
    quantity : str
    change : PopulationFit
        The hierarchical model of the changes (units of the quantity).
    log_ratio : PopulationFit or None
        The model of the log ratios (``None`` where a value is not positive).
    classical : ClassicalResult
        Paired t analysis of the same per-subject changes.
    classical_log_ratio : ClassicalResult or None
    notes : tuple of str
        What was left out or does not fit, in plain words.
    checks : dict
        Residual checks of the normal model: ``max_abs_z``, ``n_outliers``
        (``|z| > OUTLIER_Z``), ``shapiro_p``.
    """

    keys: dict
    quantity: str
    change: PopulationFit
    log_ratio: PopulationFit | None
    classical: ClassicalResult
    classical_log_ratio: ClassicalResult | None
    notes: tuple[str, ...]
    checks: dict

    def ratio_summary(self) -> Summary | None:
        r"""Population ratio loaded/reference: the geometric-mean ratio :math:`e^{\mu}`.

        :math:`\mu` is the population mean log ratio. Summarised on the log scale and
        transformed back, so that a few subjects (whose :math:`\mu` has heavy
        :math:`t_{n-2}` tails, where :math:`E[e^{\mu}]` does not exist) still give
        sensible numbers: ``mean`` :math:`e^{E[\mu]}` (the posterior median for a
        symmetric posterior of :math:`\mu`), ``sd`` :math:`e^{E[\mu]} \mathrm{sd}(\mu)`
        (delta method), the interval :math:`e^{\mathrm{HDI}_{95}(\mu)}`.
        """
        if self.log_ratio is None:
            return None
        s = summarize(self.log_ratio.mean)
        center = math.exp(s.mean)
        return Summary(center, center * s.sd, math.exp(s.hdi_low), math.exp(s.hdi_high))

    def to_dict(self) -> dict[str, Any]:
        """The JSON row of the ``"population"`` list."""
        q = quantity(self.quantity)
        ratio = self.ratio_summary()
        c = self.classical.to_dict()
        if self.classical_log_ratio is not None:
            cl = self.classical_log_ratio
            c["ratio"] = {
                "mean": math.exp(cl.mean),
                "ci95": [math.exp(cl.ci95_low), math.exp(cl.ci95_high)],
            }
        fit = self.change.to_dict()
        return {
            **self.keys,
            "quantity": self.quantity,
            "unit": q.unit,
            "definition": q.change_definition,
            "mean_change": fit["mean"],
            "ratio": ratio.to_dict() if ratio is not None else None,
            "between_subject_sd": fit["between_subject_sd"],
            "p_increase": fit["p_increase"],
            "n_subjects": fit["n_subjects"],
            "tails": fit["tails"],
            "nu": fit["nu"],
            "converged": fit["converged"],
            "covariates": fit["covariates"],
            "subjects": fit["subjects"],
            "classical": c,
            "checks": self.checks,
            "notes": list(self.notes),
        }


class PopulationEffects(NamedTuple):
    """Population rows of an export (:func:`population_effects`).

    Attributes
    ----------
    rows : tuple of PopulationRow
    skipped : tuple of dict
        Site pairs and quantities not modelled, with ``reason``.
    """

    rows: tuple[PopulationRow, ...]
    skipped: tuple[dict, ...]

    def to_dict(self) -> list[dict[str, Any]]:
        """The ``"population"`` list of the JSON output."""
        return [r.to_dict() for r in self.rows]

    def summary(self):
        """``pandas.DataFrame``: one line per row (keys, quantity, summaries, classical)."""
        import pandas as pd

        out = []
        for r in self.rows:
            line = {**r.keys, "quantity": r.quantity, "n_subjects": r.change.n_subjects}
            ratio = r.ratio_summary()
            for name, s in (
                ("mean_change", r.change.mean_summary()),
                ("ratio", ratio),
                ("between_subject_sd", r.change.between_sd_summary()),
            ):
                nan = Summary(math.nan, math.nan, math.nan, math.nan)
                s = s if s is not None else nan
                line.update(
                    {
                        f"{name}_mean": s.mean,
                        f"{name}_hdi95_low": s.hdi_low,
                        f"{name}_hdi95_high": s.hdi_high,
                    }
                )
            line["p_increase"] = r.change.p_increase
            cl = r.classical
            line.update(
                {
                    "classical_mean": cl.mean,
                    "classical_ci95_low": cl.ci95_low,
                    "classical_ci95_high": cl.ci95_high,
                    "classical_p": cl.p_value,
                }
            )
            out.append(line)
        return pd.DataFrame(out)


# ---------------------------------------------------------------------------
# per-subject effects
# ---------------------------------------------------------------------------


def _condition_pairs(conditions, pair_by, reference, loaded):
    """``(group key, subject, date, ref row, loaded row)`` of every pair, date by date."""
    from ..export import CONDITION_KEYS, find_pairs

    df = conditions.copy()
    for col in CONDITION_KEYS:
        df[col] = df[col].fillna("").astype(str) if col in df else ""
    dates = df[DATE_COLUMN].fillna("").astype(str) if DATE_COLUMN in df else ""
    df[DATE_COLUMN] = dates
    out = []
    for date, part in df.groupby(DATE_COLUMN, sort=True):
        index = {tuple(r[list(CONDITION_KEYS)]): r for _, r in part.iterrows()}
        for ref, load in find_pairs(part, pair_by, reference, loaded):
            r, lo = index[tuple(ref)], index[tuple(load)]
            key = (
                r["object"],
                r["location"],
                r["side"],
                r["state"],
                r["pattern"],
                lo["state"],
                lo["pattern"],
            )
            out.append((key, r["subject"], date, r, lo))
    return out


def _pair_quantity_rows(pairs):
    """``(group key, subject, date, row)`` of a pairs table (``ExportAnalysis.pairs``)."""
    out: list[tuple[Any, ...]] = []
    if pairs is None or len(pairs) == 0:
        return out
    for _, r in pairs.iterrows():
        key = tuple(str(r.get(k, "") if r.get(k) is not None else "") for k in GROUP_KEYS)
        date = str(r.get(DATE_COLUMN, "") or "")
        out.append((key, str(r["subject"]), date, r))
    return out


def _subject_effect(q: str, ref, load) -> tuple[float, float, float, float]:
    """``(change, sd, log ratio, sd)`` of a subject (rows of conditions or of a pair)."""
    meta = quantity(q)
    mean_col, sd_col = posterior_columns(q)
    if meta.kind == "condition":
        mr, sr = float(ref[mean_col]), float(ref[sd_col])
        ml, sl = float(load[mean_col]), float(load[sd_col])
        change, sd = ml - mr, math.hypot(sl, sr)
        if mr > 0 and ml > 0:
            return change, sd, math.log(ml / mr), math.hypot(sl / ml, sr / mr)
        return change, sd, math.nan, math.nan
    m, s = float(load[mean_col]), float(load[sd_col])
    r = meta.ratio_offset + m
    log = (math.log(r), s / r) if r > 0 else (math.nan, math.nan)
    return m - meta.null, s, *log


# ---------------------------------------------------------------------------
# covariates
# ---------------------------------------------------------------------------


def _covariate_values(sub, name: str, side: str):
    """``(values or None, reasons)``: one column per subject, and why a value is unusable."""
    reasons: dict[str, str] = {}
    if name == "gender":
        g = sub["gender"].fillna("").astype(str)
        reasons = {s: "no Gender" for s, v in g.items() if not v}
        return g, reasons
    if name == "bmi":
        b = sub["bmi"].astype(float)
        for s, v in b.items():
            if not math.isfinite(v):
                reasons[s] = "no BMI"
            elif not BMI_RANGE[0] <= v <= BMI_RANGE[1]:
                reasons[s] = (
                    f"BMI {v:g} is implausible (outside {BMI_RANGE[0]:g}-"
                    f"{BMI_RANGE[1]:g} kg/m²; check its Height and Weight)"
                )
        return b, reasons
    if name == "dominant_side":
        d = sub["dominant_side"].fillna("").astype(str)
        if not side_letter(side):
            return None, {}
        return (d == side_letter(side)).astype(float), {
            s: "no Dominant side" for s, v in d.items() if not v
        }
    raise InputError(
        "covariates", f"unknown covariate {name!r}", f"use one of {', '.join(COVARIATES)}"
    )


def _covariates(info, subjects, names, side):
    """Regressors of one row: ``(subjects kept, columns, notes)``.

    A subject without a usable value of a covariate is left out of the row (named in the
    notes); a covariate unusable for half of the subjects or more, or the same for all,
    is left out instead.
    """
    subjects = list(subjects)
    if not names:
        return subjects, {}, []
    if info is None:
        return subjects, {}, ["covariates need the export's subject columns; none used"]
    sub = info.reindex(subjects)
    values: dict[str, Any] = {}
    notes: list[str] = []
    excluded: dict[str, Any] = {}
    for name in names:
        v, reasons = _covariate_values(sub, name, side)
        if v is None:
            notes.append(f"{name} left out: the row has no side")
        elif len(reasons) * 2 >= len(subjects):
            notes.append(
                f"{name} left out: unusable for {len(reasons)} of {len(subjects)} subjects"
            )
        else:
            values[name] = v
            for s, why in reasons.items():
                excluded.setdefault(s, []).append(why)
    keep = [s for s in subjects if s not in excluded]
    for s, why in excluded.items():
        notes.append(f"{s} left out of this covariate model: {'; '.join(why)}")
    cols: dict[str, np.ndarray] = {}
    for name, v in values.items():
        v = v.reindex(keep)
        if name == "gender":
            levels = sorted(set(v))
            if len(levels) < 2:
                notes.append("gender left out: one gender only")
            for lvl in levels[1:]:
                cols[f"gender[{lvl}]"] = (v == lvl).to_numpy(dtype=float)
            continue
        arr = v.to_numpy(dtype=float)
        if np.ptp(arr) == 0:
            notes.append(f"{name} left out: the same for every subject")
            continue
        cols["measured_side_dominant" if name == "dominant_side" else name] = arr
    return keep, cols, notes


# ---------------------------------------------------------------------------
# the cohort
# ---------------------------------------------------------------------------


def _checks(fit: PopulationFit) -> dict[str, Any]:
    """Residual checks: largest ``|z|``, subjects beyond :data:`OUTLIER_Z`, Shapiro-Wilk p."""
    from scipy import stats

    z = fit.standardized_residuals()
    shapiro = float(stats.shapiro(z).pvalue) if z.size >= 3 and np.ptp(z) > 0 else math.nan
    return {
        "max_abs_z": float(np.max(np.abs(z))),
        "n_outliers": int(np.sum(np.abs(z) > OUTLIER_Z)),
        "shapiro_p": shapiro,
    }


def population_effects(
    conditions,
    *,
    reference: str,
    loaded: str,
    pair_by: Literal["state", "pattern"] = "pattern",
    pairs=None,
    quantities: Sequence[str] | None = None,
    covariates: Sequence[str] = (),
    info=None,
    tails: Literal["normal", "student"] = "normal",
    nu: float = 4.0,
    n_draws: int = 4000,
    rng: RNGLike = None,
) -> PopulationEffects:
    """Population effect of a reference -> loaded condition, per site pair and quantity.

    Parameters
    ----------
    conditions : pandas.DataFrame
        One row per condition with the condition keys, optionally :data:`DATE_COLUMN`,
        and ``{q}_posterior_mean``/``_sd`` of each condition quantity (e.g. from
        :func:`condition_summaries`).
    reference, loaded : str
        Reference and loaded State names or Pattern texts
        (:func:`bayesmuscle.export.find_pairs`).
    pair_by : {"pattern", "state"}, default "pattern"
    pairs : pandas.DataFrame, optional
        Pair posteriors (``ExportAnalysis.pairs``: :data:`GROUP_KEYS`, subject and
        ``Pi_T_mean``/``_sd``, ``r_alpha_mean``/``_sd``) for the pair quantities.
    quantities : sequence of str, optional
        Default: every condition quantity with columns in ``conditions`` and every
        pair quantity with columns in ``pairs``.
    covariates : sequence of {"gender", "bmi", "dominant_side"}
        Regressors from ``info`` (:func:`subject_info`).
    info : pandas.DataFrame, optional
    tails : {"normal", "student"}, default "normal"
    nu : float, default 4
    n_draws : int, default 4000
    rng : numpy.random.Generator, int or None
        With an int seed each row's seed is labelled by its keys and quantity, so a
        row does not depend on which others were computed.

    Returns
    -------
    PopulationEffects
    """
    if quantities is None:
        quantities = [q for q in CONDITION_QUANTITIES if posterior_columns(q)[0] in conditions]
        if pairs is not None:
            quantities += [q for q in PAIR_QUANTITIES if posterior_columns(q)[0] in pairs]
    for q in quantities:
        meta = quantity(q)
        table = conditions if meta.kind == "condition" else pairs
        if table is None or not set(posterior_columns(q)) <= set(table.columns):
            raise InputError(
                "population",
                f"no posterior of {q} per {'condition' if meta.kind == 'condition' else 'pair'}",
                "analyse the export first, or leave the quantity out",
            )
    records: dict[tuple, dict[str, list]] = {}
    seen: dict[tuple, set] = {}
    dropped: dict[tuple, int] = {}

    def add(key, subject, q, ref, load):
        if subject in seen.setdefault((key, q), set()):
            dropped[(key, q)] = dropped.get((key, q), 0) + 1
            return
        effect = _subject_effect(q, ref, load)
        if not (math.isfinite(effect[0]) and math.isfinite(effect[1])):
            return
        seen[(key, q)].add(subject)
        rec = records.setdefault((key, q), {"subject": [], "effect": []})
        rec["subject"].append(subject)
        rec["effect"].append(effect)

    cond_q = [q for q in quantities if quantity(q).kind == "condition"]
    pair_q = [q for q in quantities if quantity(q).kind == "pair"]
    if cond_q:
        matched = _condition_pairs(conditions, pair_by, reference, loaded)
        if not matched:
            raise pairing_error(conditions, pair_by, reference, loaded)
        for key, subject, _, r, lo in matched:
            for q in cond_q:
                add(key, subject, q, r, lo)
    if pair_q:
        for key, subject, _, r in sorted(_pair_quantity_rows(pairs), key=lambda t: t[2]):
            for q in pair_q:
                add(key, subject, q, r, r)
    base = base_seed(rng)
    rows, skipped = [], []
    for (key, q), rec in sorted(
        records.items(), key=lambda kv: (kv[0][0], quantities.index(kv[0][1]))
    ):
        keys = dict(zip(GROUP_KEYS, key, strict=True))
        subjects = rec["subject"]
        eff = np.array(rec["effect"], dtype=float)
        keep, cols, notes = _covariates(info, subjects, covariates, keys["side"])
        if len(keep) < len(subjects):
            eff = eff[[subjects.index(s) for s in keep]]
            subjects = keep
        if dropped.get((key, q)):
            notes.append(
                f"{dropped[(key, q)]} later-date pair(s) of subjects already counted "
                "were left out (first date used)"
            )
        need = MIN_SUBJECTS + len(cols)
        if len(subjects) < need:
            skipped.append(
                {
                    **keys,
                    "quantity": q,
                    "n_subjects": len(subjects),
                    "reason": f"fewer than {need} subjects",
                }
            )
            continue
        seed = labelled_seed(base, "population", *key, q)
        gen = as_generator(seed)
        label = (
            f"{keys['reference_pattern'] or keys['reference_state']} -> "
            f"{keys['loaded_pattern'] or keys['loaded_state']} {keys['side']} {q}"
        )
        change = fit_population(
            eff[:, 0],
            eff[:, 1],
            subjects=subjects,
            covariates=cols,
            tails=tails,
            nu=nu,
            n_draws=n_draws,
            rng=gen,
            source=label,
        )
        log_ratio, classical_log = None, None
        if np.isfinite(eff[:, 2:]).all():
            log_ratio = fit_population(
                eff[:, 2],
                eff[:, 3],
                subjects=subjects,
                covariates=cols,
                tails=tails,
                nu=nu,
                n_draws=n_draws,
                rng=gen,
                source=label,
            )
            classical_log = classical_one_sample(eff[:, 2])
        else:
            notes.append("ratio left out: a value is not positive")
        checks = _checks(change)
        if tails == "normal" and (checks["n_outliers"] or checks["shapiro_p"] < SHAPIRO_P):
            notes.append(
                "the normal between-subject model does not fit well (an outlying "
                "subject or heavy tails): try the robust Student-t model"
            )
        if not change.converged:
            notes.append("the MCMC run did not converge: treat the intervals with caution")
        rows.append(
            PopulationRow(
                keys,
                q,
                change,
                log_ratio,
                classical_one_sample(eff[:, 0]),
                classical_log,
                tuple(notes),
                checks,
            )
        )
    return PopulationEffects(tuple(rows), tuple(skipped))


def condition_levels(conditions, row: PopulationRow, rng: RNGLike = 0) -> dict[str, np.ndarray]:
    """Posterior draws of the population mean of each condition of a row.

    The reference and the loaded condition of the row's site pair, each over the
    row's subjects (their first date): the same hierarchical model
    (:func:`~bayesmuscle.population.hierarchical.fit_population`) of the subjects'
    condition values, fed by each value's posterior mean and sd. For the densities
    of :func:`~bayesmuscle.population.figures.plot_condition_densities`.

    Parameters
    ----------
    conditions : pandas.DataFrame
        As for :func:`population_effects`.
    row : PopulationRow
        A row of a condition quantity.
    rng : numpy.random.Generator, int or None

    Returns
    -------
    dict of str to numpy.ndarray
        ``{condition label: draws}``, reference first; empty for a pair quantity or
        too few subjects.
    """
    q = row.quantity
    if quantity(q).kind != "condition":
        return {}
    mean_col, sd_col = posterior_columns(q)
    df = conditions.copy()
    for col in ("object", "location", "side", "state", "pattern", "subject"):
        df[col] = df[col].fillna("").astype(str) if col in df else ""
    if DATE_COLUMN not in df:
        df[DATE_COLUMN] = ""
    df[DATE_COLUMN] = df[DATE_COLUMN].fillna("").astype(str)
    k = row.keys
    site = (
        (df["object"] == k["object"])
        & (df["location"] == k["location"])
        & (df["side"] == k["side"])
    )
    gen = as_generator(rng)
    out: dict[str, np.ndarray] = {}
    subjects = set(row.change.subjects)
    for which in ("reference", "loaded"):
        state, pattern = k[f"{which}_state"], k[f"{which}_pattern"]
        part = df[site & (df["state"] == state) & (df["pattern"] == pattern)]
        part = part[part["subject"].isin(subjects)].sort_values(DATE_COLUMN)
        part = part.drop_duplicates("subject")
        y = part[mean_col].to_numpy(dtype=float)
        s = part[sd_col].to_numpy(dtype=float)
        ok = np.isfinite(y) & np.isfinite(s)
        if ok.sum() < MIN_SUBJECTS:
            return {}
        fit = fit_population(
            y[ok], s[ok], subjects=list(part["subject"][ok]), n_draws=4000, rng=gen
        )
        out[pattern or state] = np.asarray(fit.mean)
    return out
