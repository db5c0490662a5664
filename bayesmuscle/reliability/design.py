r"""Reliability studies from a device export or a store: sessions, rows, Bland-Altman.

A reliability study measures the same sites of several subjects repeatedly. What
"repeatedly" means is the design (``by``):

``"date"`` (test-retest across days)
    The occasions are each subject's visits (its conditions on distinct dates,
    numbered 1, 2, ... in date order; two measurements on one date are two
    visits); a session's value is the condition's mean and its known variance
    the squared standard error of that mean
    (:class:`~bayesmuscle.reliability.session.SessionValue`).
``"multiscan"`` (within one visit)
    The unit is one visit (subject, date, measurement), the occasions its
    multiscans 1, 2, ...; a multiscan's value is the mean of its taps and its
    known variance :math:`\tilde s^2/n` with :math:`\tilde s^2` its taps'
    variance shrunk towards the site's pooled one (prior weight
    :data:`POOLED_DOF` degrees of freedom: five taps alone say little about
    their scatter), floored at the rounding variance.
``"rater"`` (between operators)
    The occasions are the operators of an Operator/Rater/Examiner column; a
    subject's sessions by one operator are replicates of that occasion.

Every site (Pattern, Object, Location, State, Side) and quantity (the device's
``F_hz``, ``S_n_per_m``, ``D``, ``R_ms``, ``C``, and ``Pi_T`` where reference/
loaded pairs were fitted) gets one row from
:func:`~bayesmuscle.reliability.variance.variance_components`. ``n_subjects`` is
the number of subjects with at least two occasions at the site (those that carry
the information). A site or quantity without two such subjects is left out and
said so in :attr:`ReliabilityTable.notes`; a design the data do not have at all
(one date per subject for ``"date"``, no operator column for ``"rater"``) is an
error that names the design the data allow.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from .._random import RNGLike, as_generator
from ..errors import InputError
from ..export import SITE_KEYS, assign_multiscans, condition_keys
from ..inference.sampling import Summary
from .session import DEFAULT_RESOLUTION, DEVICE_QUANTITIES
from .variance import VarianceComponents, variance_components

__all__ = [
    "DESIGNS",
    "POOLED_DOF",
    "ROW_KEYS",
    "ReliabilityRow",
    "ReliabilityTable",
    "check_design",
    "multiscan_within_var",
    "plot_bland_altman",
    "reliability_table",
    "sessions_from_export",
]

#: The designs (module docstring).
DESIGNS = ("date", "multiscan", "rater")
#: Prior degrees of freedom of the site's pooled tap variance in a multiscan's own.
POOLED_DOF = 4.0
#: Keys of a row's JSON object, exactly.
ROW_KEYS = ("pattern", "side", "parameter", "n_subjects", "icc", "icc_3_1", "sem", "mdc95")
#: Columns of a sessions table (:func:`sessions_from_export`).
SESSION_COLUMNS = (
    "pattern",
    "side",
    "parameter",
    "subject",
    "unit",
    "occasion",
    "value",
    "within_var",
)
_SITE = ("pattern", "object", "location", "state", "side")


class ReliabilityRow(NamedTuple):
    """One site and quantity of a reliability study.

    Attributes
    ----------
    pattern, side : str
        The site (the Pattern, with Object, Location and State where the Pattern
        alone does not tell sites apart).
    parameter : str
        ``F_hz``, ``S_n_per_m``, ``D``, ``R_ms``, ``C`` or ``Pi_T``.
    n_subjects : int
        Subjects with at least two occasions.
    icc, icc_3_1, sem, mdc95 : Summary
        ICC(2,1), ICC(3,1), SEM and MDC95 (the last two in the parameter's unit).
    components : VarianceComponents
        The whole posterior.
    """

    pattern: str
    side: str
    parameter: str
    n_subjects: int
    icc: Summary
    icc_3_1: Summary
    sem: Summary
    mdc95: Summary
    components: VarianceComponents

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of one row: exactly :data:`ROW_KEYS`."""
        return {
            "pattern": self.pattern,
            "side": self.side,
            "parameter": self.parameter,
            "n_subjects": self.n_subjects,
            "icc": self.icc.to_dict(),
            "icc_3_1": self.icc_3_1.to_dict(),
            "sem": self.sem.to_dict(),
            "mdc95": self.mdc95.to_dict(),
        }


class ReliabilityTable(NamedTuple):
    """A reliability study's rows, the sessions behind them and what was left out.

    Attributes
    ----------
    by : str
        The design (:data:`DESIGNS`).
    rows : tuple of ReliabilityRow
    sessions : pandas.DataFrame
        The sessions analysed (:data:`SESSION_COLUMNS`).
    notes : tuple of str
    """

    by: str
    rows: tuple[ReliabilityRow, ...]
    sessions: Any
    notes: tuple[str, ...] = ()

    def to_list(self) -> list[dict[str, Any]]:
        """The JSON of ``bayesmuscle reliability --json``: one object per row."""
        return [r.to_dict() for r in self.rows]

    def summary(self):
        """A pandas DataFrame: one row per site and quantity, posterior means and HDIs."""
        import pandas as pd

        out = []
        for r in self.rows:
            row: dict[str, Any] = {
                "pattern": r.pattern,
                "side": r.side,
                "parameter": r.parameter,
                "n_subjects": r.n_subjects,
            }
            for name in ("icc", "icc_3_1", "sem", "mdc95"):
                s = getattr(r, name)
                row.update(
                    {
                        name: s.mean,
                        f"{name}_hdi95_low": s.hdi_low,
                        f"{name}_hdi95_high": s.hdi_high,
                    }
                )
            row["converged"] = r.components.converged
            out.append(row)
        return pd.DataFrame(out)

    def plot(self, parameters: Sequence[str] | None = None, max_sites: int = 6):
        """Bland-Altman figure (:func:`plot_bland_altman`)."""
        return plot_bland_altman(self, parameters, max_sites=max_sites)


def _site_labels(df) -> dict[tuple, str]:
    """A readable label per site: the Pattern, with more fields where it is ambiguous."""
    sites = sorted({tuple(k) for k in df[list(_SITE[:-1])].itertuples(index=False)})
    by_pattern: dict[str, list[tuple]] = {}
    for s in sites:
        by_pattern.setdefault(s[0], []).append(s)
    out = {}
    for s in sites:
        if len(by_pattern[s[0]]) == 1 and s[0]:
            out[s] = s[0]
        else:
            out[s] = " / ".join(v for v in s if v) or "unnamed site"
    return out


def _visit_sessions(df, resolution, quantities):
    """One session per condition (``by="date"``/``"rater"``), its value per quantity.

    The value and known variance of :func:`~bayesmuscle.reliability.session.
    session_value` (tap mean; pooled within-multiscan variance over ``n``, floored at
    the rounding), computed for all conditions at once.
    """
    keys = [*SITE_KEYS, "state", "pattern", "date", "measurement_id", "operator"]
    out = []
    for q in quantities:
        if q not in df:
            continue
        d = df[np.isfinite(df[q])]
        step = resolution.get(q) or DEFAULT_RESOLUTION[q]
        ms = d.groupby([*keys, "multiscan"], sort=True)[q].agg(["var", "count"])
        ms["ss"] = ms["var"].fillna(0.0) * (ms["count"] - 1)
        c = ms.groupby(level=keys, sort=True).agg(
            n=("count", "sum"), m=("count", "size"), ss=("ss", "sum")
        )
        whole = d.groupby(keys, sort=True)[q].agg(["mean", "var"])
        c = c.join(whole)
        single = c["n"] == c["m"]  # every multiscan a single tap: the taps' variance
        dof = np.where(single, c["n"] - 1, c["n"] - c["m"])
        ss = np.where(single, c["var"].fillna(0.0) * (c["n"] - 1), c["ss"])
        with np.errstate(divide="ignore", invalid="ignore"):
            s2 = np.maximum(ss / dof, step**2 / 12.0)
        c = c.assign(within_var=s2 / c["n"])[c["n"] >= 2]
        for key, row in zip(c.index, c.itertuples(index=False), strict=True):
            out.append(
                {
                    **dict(zip(keys, key, strict=True)),
                    "parameter": q,
                    "value": float(row.mean),
                    "within_var": float(row.within_var),
                }
            )
    return out


def multiscan_within_var(stats, site_keys, step: float):
    r"""Known variance of each multiscan's mean: tap variance shrunk to the site's, over n.

    Parameters
    ----------
    stats : pandas.DataFrame
        One row per multiscan with ``var`` (of its taps, ddof 1; NaN with one tap),
        ``count`` (taps) and the ``site_keys`` columns.
    site_keys : sequence of str
        The columns of a site (the pooled variance is the site's).
    step : float
        Rounding step of the quantity (floor ``step**2 / 12`` of the tap variance).

    Returns
    -------
    pandas.Series
        :math:`\tilde s^2 / n`, :math:`\tilde s^2 = ((n - 1) s^2 + \nu_0 s_p^2) /
        (n - 1 + \nu_0)`, :math:`\nu_0` = :data:`POOLED_DOF`, :math:`s_p^2` the site's
        pooled tap variance.
    """
    dof = (stats["count"] - 1).clip(lower=0)
    ss = stats["var"].fillna(0.0) * dof
    by = [stats[k] for k in site_keys]
    pooled = ss.groupby(by).transform("sum") / dof.groupby(by).transform("sum").clip(lower=1)
    s2 = ((ss + POOLED_DOF * pooled) / (dof + POOLED_DOF)).clip(lower=step**2 / 12.0)
    return s2 / stats["count"]


def _multiscan_sessions(df, resolution, quantities):
    """One session per multiscan (``by="multiscan"``), shrunk tap variances."""
    keys = [*SITE_KEYS, "state", "pattern", "date", "measurement_id", "operator"]
    site_keys = [k for k in keys if k not in ("subject", "date", "measurement_id", "operator")]
    out = []
    for q in quantities:
        if q not in df:
            continue
        step = resolution.get(q) or DEFAULT_RESOLUTION[q]
        d = df[np.isfinite(df[q])]
        st = d.groupby([*keys, "multiscan"], sort=True)[q].agg(["mean", "var", "count"])
        st = st.reset_index()
        st = st.assign(within_var=multiscan_within_var(st, site_keys, step))
        for row in st.to_dict(orient="records"):
            out.append(
                {
                    **{k: row[k] for k in keys},
                    "multiscan": int(row["multiscan"]),
                    "parameter": q,
                    "value": float(row["mean"]),
                    "within_var": float(row["within_var"]),
                }
            )
    return out


def sessions_from_export(df, by: str = "date", pairs=None, quantities=DEVICE_QUANTITIES):
    """The sessions table of a reliability design (module docstring) from an export.

    Parameters
    ----------
    df : pandas.DataFrame
        A table from :func:`~bayesmuscle.recording.read_device_export`.
    by : {"date", "multiscan", "rater"}
    pairs : pandas.DataFrame, optional
        :attr:`~bayesmuscle.export.ExportAnalysis.pairs` of the same export: adds
        ``Pi_T`` sessions (the pair's posterior mean and variance; ``"date"`` and
        ``"rater"`` only), under the reference condition's site.
    quantities : sequence of str
        Device quantities to include.

    Returns
    -------
    pandas.DataFrame
        :data:`SESSION_COLUMNS`, plus ``site`` (a tuple).

    Raises
    ------
    InputError
        An unknown design, or one the export does not allow (with the one it does).
    """
    import pandas as pd

    if by not in DESIGNS:
        raise InputError("--by", f"{by!r} is not a design", f"give one of {', '.join(DESIGNS)}")
    source = df.attrs.get("source", "export")
    resolution = df.attrs.get("resolution", {})
    df = assign_multiscans(condition_keys(df))
    rows = (_multiscan_sessions if by == "multiscan" else _visit_sessions)(
        df, resolution, quantities
    )
    if pairs is not None and len(pairs) and by != "multiscan":
        for p in pairs.to_dict(orient="records"):
            sd = p["Pi_T_sd"]
            if not (math.isfinite(p["Pi_T_mean"]) and math.isfinite(sd)):
                continue
            rows.append(
                {
                    **{k: p[k] for k in (*SITE_KEYS, "date", "measurement_id", "operator")},
                    "state": p["reference_state"],
                    "pattern": p["reference_pattern"],
                    "parameter": "Pi_T",
                    "value": float(p["Pi_T_mean"]),
                    "within_var": float(sd) ** 2,
                }
            )
    s = pd.DataFrame(rows)
    if s.empty:
        raise InputError(source, "no condition with 2 or more taps", "export whole multiscans")
    labels = _site_labels(df)
    s["site"] = [tuple(r) for r in s[list(_SITE)].itertuples(index=False)]
    s["pattern"] = [labels[t[:-1]] for t in s["site"]]
    visit = ["date", "measurement_id", "operator"]
    if by == "date":
        s["unit"] = s["subject"]
        s["occasion"] = (
            s.sort_values(visit).groupby(["site", "subject", "parameter"]).cumcount() + 1
        )
    elif by == "multiscan":
        s["unit"] = [
            " ".join(x) for x in s[["subject", *visit]].astype(str).itertuples(index=False)
        ]
        s["occasion"] = s["multiscan"]
    else:
        s["unit"] = s["subject"]
        s["occasion"] = s["operator"]
    check_design(s, by, source)
    return s


def check_design(s, by: str, source: str) -> None:
    """Refuse a design the data do not have, naming the one they allow."""
    if by == "rater" and not (s["operator"] != "").any():
        raise InputError(
            source,
            "--by rater needs an Operator (Rater, Examiner) column",
            "export the operator of each measurement, or use --by date or --by multiscan",
        )
    occ = s.groupby(["site", "parameter", "unit"])["occasion"].nunique()
    if (occ >= 2).groupby(level=[0, 1]).sum().max() >= 2:
        return
    hints = {
        "date": "every subject was measured on one date only at each site; for the "
        "multiscans within a visit use --by multiscan",
        "multiscan": "no visit has two or more multiscans of a site; for test-retest "
        "across days use --by date",
        "rater": "no subject was measured by two or more operators at a site",
    }
    raise InputError(
        source,
        f"the design does not allow --by {by}: {hints[by]}",
        "at least 2 subjects need 2 or more occasions at one site",
    )


def _fit_row(args):
    value, unit, occasion, within, gen, label = args
    return variance_components(value, unit, occasion, within, rng=gen, label=label)


def reliability_table(
    sessions,
    by: str,
    *,
    parameters: Sequence[str] | None = None,
    workers: int = 1,
    rng: RNGLike = None,
    notes: Sequence[str] = (),
) -> ReliabilityTable:
    """ICC(2,1), ICC(3,1), SEM and MDC95 of every site and quantity of a sessions table.

    Parameters
    ----------
    sessions : pandas.DataFrame
        From :func:`sessions_from_export` (or the store's equivalent).
    by : str
        The design (for the record).
    parameters : sequence of str, optional
        Only these quantities.
    workers : int, default 1
        Processes for the rows (results do not depend on it).
    rng : numpy.random.Generator, int or None
        One child stream per row, in row order.
    notes : sequence of str
        Notes to carry (e.g. from reading the file).

    Returns
    -------
    ReliabilityTable
    """
    notes = list(notes)
    s = sessions if parameters is None else sessions[sessions["parameter"].isin(parameters)]
    order = [*DEVICE_QUANTITIES, "Pi_T", "Pi_d"]
    groups = sorted(
        s.groupby(["site", "parameter"], sort=False),
        key=lambda kv: (kv[0][0], order.index(kv[0][1]) if kv[0][1] in order else 99),
    )
    gens = as_generator(rng).spawn(max(len(groups), 1))
    jobs, meta = [], []
    for ((site, q), g), gen in zip(groups, gens, strict=False):
        occ = g.groupby("unit")["occasion"].nunique()
        informative = occ[occ >= 2].index
        n_subjects = int(g[g["unit"].isin(informative)]["subject"].nunique())
        label = f"{g['pattern'].iloc[0]} {site[-1]} {q}".strip()
        if len(informative) < 2:
            notes.append(
                f"{label}: left out ({len(informative)} subject(s) with 2 or more "
                "occasions; at least 2 are needed)"
            )
            continue
        arrays = (g["value"], g["unit"], g["occasion"].astype(str), g["within_var"])
        jobs.append((*(a.to_numpy() for a in arrays), gen, label))
        meta.append((g["pattern"].iloc[0], site[-1], q, n_subjects, label))
    if workers > 1 and len(jobs) > 1:
        from .._parallel import local_pool

        with local_pool(workers, start_method="fork") as ex:
            fits = list(ex.map(_fit_row, jobs, chunksize=2))
    else:
        fits = [_fit_row(j) for j in jobs]
    rows = []
    for (pattern, side, q, n_subjects, label), vc in zip(meta, fits, strict=True):
        if not vc.converged:
            why = "; ".join(vc.diagnostics.reasons)
            notes.append(f"{label}: the posterior did not converge ({why})")
        sm = vc.summaries()
        rows.append(
            ReliabilityRow(
                pattern, side, q, n_subjects, sm["icc"], sm["icc_3_1"], sm["sem"], sm["mdc95"], vc
            )
        )
    if not rows:
        raise InputError(
            "reliability",
            "no site has 2 subjects with 2 or more occasions",
            "measure more subjects repeatedly",
        )
    return ReliabilityTable(by, tuple(rows), s, tuple(notes))


def plot_bland_altman(table: ReliabilityTable, parameters=None, *, max_sites: int = 6):
    """Bland-Altman plots: one row of panels per site, one panel per quantity.

    Each panel shows, for every unit with occasions 1 and 2 (the first two), the
    difference (2 - 1) against the mean, the mean difference (bias), the 95 %
    limits of agreement (bias ± 1.96 sd of the differences) and ± the posterior
    mean MDC95 of the row.

    Parameters
    ----------
    table : ReliabilityTable
    parameters : sequence of str, optional
        Default: every quantity of the table.
    max_sites : int, default 6
        Sites drawn (the first ones).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..plots import new_figure

    rows = [r for r in table.rows if parameters is None or r.parameter in parameters]
    sites = list(dict.fromkeys((r.pattern, r.side) for r in rows))[:max_sites]
    params = list(dict.fromkeys(r.parameter for r in rows))
    fig = new_figure(width_in=2.6 * len(params) + 0.6, height_in=2.3 * len(sites) + 0.6)
    axes = np.atleast_2d(fig.subplots(len(sites), len(params), squeeze=False))
    s = table.sessions
    for i, site in enumerate(sites):
        for j, q in enumerate(params):
            ax = axes[i, j]
            row = next((r for r in rows if (r.pattern, r.side) == site and r.parameter == q), None)
            if row is None:
                ax.set_axis_off()
                continue
            g = s[(s["pattern"] == site[0]) & (s["side"] == site[1]) & (s["parameter"] == q)]
            wide = g.pivot_table(index="unit", columns="occasion", values="value", aggfunc="mean")
            cols = sorted(wide.columns, key=str)[:2]
            if len(cols) == 2:
                pair = wide[cols].dropna()
                mean, diff = pair.mean(axis=1), pair[cols[1]] - pair[cols[0]]
                bias, sd = float(diff.mean()), float(diff.std(ddof=1)) if len(diff) > 1 else 0
                ax.scatter(mean, diff, s=12, alpha=0.8)
                ax.axhline(bias, color="k", lw=1, label="bias")
                for sign in (-1, 1):
                    ax.axhline(
                        bias + sign * 1.96 * sd,
                        color="k",
                        ls="--",
                        lw=0.8,
                        label="95 % limits" if sign > 0 else None,
                    )
                    ax.axhline(
                        sign * row.mdc95.mean,
                        color="C3",
                        ls=":",
                        lw=1,
                        label="± MDC95" if sign > 0 else None,
                    )
            ax.set_title(f"{site[0]} {site[1]}: {q}", fontsize="small")
            ax.tick_params(labelsize="x-small")
            if i == len(sites) - 1:
                ax.set_xlabel(f"mean of occasions {cols[0]}, {cols[-1]}", fontsize="x-small")
            if j == 0:
                ax.set_ylabel("difference", fontsize="x-small")
    axes[0, 0].legend(fontsize="xx-small", loc="best")
    fig.suptitle(f"Bland-Altman (--by {table.by})", fontsize="small")
    return fig
