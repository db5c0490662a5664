"""The one-page report of a subject: one self-contained HTML file (and an optional xlsx).

:func:`write_report` is a pure function of data already queried (from a store, an
export or anywhere else): a :class:`SubjectReport` holding, per site, the history of
each quantity (posterior mean and 95 % HDI per session), the latest changes (with
the site's MDC95 where known), the device parameters of the latest session and a
fitted fatigue curve where there is one. It writes

* a plain-language line per site and change -- "F rose 1.9 Hz since 3 March 2026,
  above its MDC of 0.9 Hz" (:func:`describe_change`);
* the history of each site as a figure (trend with 95 % bands) and a table;
* the changes, the device parameters and the fatigue fit as tables and figures;

with figures embedded as base64 PNG, styles inline and no scripts or external
resources, so the file opens the same in any browser, offline, and can be mailed.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping, Sequence
from datetime import date, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .._version import __version__
from ..errors import InputError
from ..inference.sampling import Summary
from ..plots import new_figure
from ..recording import atomic_write_text
from .figures import BAND_LABEL
from .quantities import QUANTITIES, axis_label

__all__ = [
    "DeviceValue",
    "FatigueCurve",
    "HistoryPoint",
    "SiteChange",
    "SiteReport",
    "SubjectReport",
    "describe_change",
    "fatigue_curve",
    "render_report",
    "write_report",
    "write_report_xlsx",
]


class HistoryPoint(NamedTuple):
    """One session's posterior of a quantity: ISO session time, mean, 95 % HDI."""

    session: str
    mean: float
    hdi_low: float
    hdi_high: float


class SiteChange(NamedTuple):
    """The change of a quantity between two sessions of a site.

    Attributes
    ----------
    quantity : str
    from_session, to_session : str
        ISO 8601 session times.
    change : Summary
        Posterior of ``to - from`` (units of the quantity).
    mdc95 : float or None
        The site's minimal detectable change (same units), where known.
    p_increase : float or None
        Posterior probability that the underlying value rose.
    """

    quantity: str
    from_session: str
    to_session: str
    change: Summary
    mdc95: float | None = None
    p_increase: float | None = None

    @property
    def exceeds_mdc(self) -> bool | None:
        """``|mean change| > MDC95`` (``None`` without an MDC)."""
        return None if self.mdc95 is None else abs(self.change.mean) > self.mdc95


class DeviceValue(NamedTuple):
    """A device parameter of one session: taps' mean, sd, CV % and the posterior."""

    mean: float
    sd: float
    cv_percent: float
    posterior: Summary | None = None


class FatigueCurve(NamedTuple):
    """A fitted fatigue/recovery curve of a site.

    Attributes
    ----------
    quantity : str
        What is tracked (``"Pi_T"``).
    time_s, mean, low, high : numpy.ndarray
        The curve's posterior mean and 95 % band on a time grid [s].
    observed_time_s, observed_mean, observed_sd : numpy.ndarray
        The sessions it was fitted to.
    parameters : dict of str to Summary
        Fitted parameters (name with unit, e.g. ``"tau_F_s"``).
    """

    quantity: str
    time_s: Any
    mean: Any
    low: Any
    high: Any
    observed_time_s: Any
    observed_mean: Any
    observed_sd: Any
    parameters: Mapping[str, Summary]


class SiteReport(NamedTuple):
    """Everything the report shows of one site (muscle and side)."""

    site: str
    side: str | None
    history: Mapping[str, Sequence[HistoryPoint]]
    changes: Sequence[SiteChange] = ()
    device: Mapping[str, DeviceValue] | None = None
    device_session: str | None = None
    fatigue: FatigueCurve | None = None
    notes: Sequence[str] = ()

    @property
    def label(self) -> str:
        """``"site (side)"``."""
        return f"{self.site} ({self.side})" if self.side else self.site


class SubjectReport(NamedTuple):
    """A subject's report: its sites, and notes for the whole page."""

    subject: str
    sites: Sequence[SiteReport]
    notes: Sequence[str] = ()
    source: str = ""


def fatigue_curve(result, series) -> FatigueCurve:
    r"""The report's :class:`FatigueCurve` of a fitted fatigue model.

    Parameters
    ----------
    result : bayesmuscle.fatigue.posterior.FatigueResult
        Its posterior holds the capacity :math:`c(t)` on ``time_grid_s`` and
        :math:`\Pi_{T,max}`; the curve is :math:`\Pi_{T,max}\,c(t)`, summarised by
        its posterior mean and the pointwise 95 % HDI.
    series : HistorySeries
        The sessions it was fitted to (``time_s``, ``mean``, ``sd``;
        :func:`bayesmuscle.store.history_series`).

    Returns
    -------
    FatigueCurve
    """
    from ..inference.sampling import summarize

    post = result.idata.posterior
    grid = np.asarray(post["time_grid_s"].values, dtype=float)
    c = np.asarray(post["c"].values, dtype=float).reshape(-1, grid.size)
    curve = np.asarray(post["Pi_T_max"].values, dtype=float).ravel()[:, None] * c
    bands = np.array(
        [(s.hdi_low, s.hdi_high) for s in (summarize(curve[:, j]) for j in range(grid.size))]
    )
    return FatigueCurve(
        "Pi_T",
        grid,
        curve.mean(axis=0),
        bands[:, 0],
        bands[:, 1],
        np.asarray(series.time_s, dtype=float),
        np.asarray(series.mean, dtype=float),
        np.asarray(series.sd, dtype=float),
        dict(result.summaries),
    )


# ---------------------------------------------------------------------------
# words
# ---------------------------------------------------------------------------


def _when(session: str) -> datetime:
    try:
        return datetime.fromisoformat(str(session))
    except ValueError:
        raise InputError(
            "report",
            f"session time {session!r} is not ISO 8601",
            "give times like 2026-03-09 or 2026-03-09T10:30",
        ) from None


def _day(session: str) -> str:
    """``"3 March 2026"``."""
    d: date = _when(session).date()
    return f"{d.day} {d:%B %Y}"


def _meta(q: str):
    meta = QUANTITIES.get(q)
    if meta is None:
        raise InputError(
            "report", f"unknown quantity {q!r}", f"use one of {', '.join(QUANTITIES)}"
        )
    return meta


def describe_change(change: SiteChange) -> str:
    """One plain-language sentence about a change.

    Examples: ``"F rose 1.9 Hz since 3 March 2026, above its MDC of 0.9 Hz
    (95 % HDI 1.2 to 2.6 Hz)."`` -- ``"D fell 0.03 since 3 March 2026, within its MDC
    of 0.10: not evidence of a change (95 % HDI -0.08 to 0.02)."`` -- without an MDC,
    ``"...; no MDC is known for this site."``
    """
    q = _meta(change.quantity)
    c = change.change
    verb = "rose" if c.mean > 0 else "fell" if c.mean < 0 else "did not change"
    amount = q.format(abs(c.mean)) if c.mean != 0 else ""
    text = f"{q.symbol} {verb} {amount}".rstrip() + f" since {_day(change.from_session)}"
    band = f"95 % HDI {q.format(c.hdi_low)} to {q.format(c.hdi_high)}"
    if change.mdc95 is None:
        tail = f" ({band}); no MDC is known for this site."
    elif change.exceeds_mdc:
        tail = f", above its MDC of {q.format(change.mdc95)} ({band})."
    else:
        tail = f", within its MDC of {q.format(change.mdc95)}: not evidence of a change ({band})."
    if change.p_increase is not None:
        tail = tail[:-1] + f"; P(increase) {change.p_increase:.2f}."
    return text + tail


# ---------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _history_figure(site: SiteReport):
    qs = [q for q, pts in site.history.items() if len(pts)]
    fig = new_figure(width_in=6.4, height_in=1.0 + 1.9 * len(qs))
    axes = np.atleast_1d(fig.subplots(len(qs), 1, sharex=True, squeeze=False)).ravel()
    for ax, q in zip(axes, qs, strict=True):
        pts = sorted(site.history[q], key=lambda p: _when(p.session))
        x = [_when(p.session) for p in pts]
        mean = np.array([p.mean for p in pts])
        ax.fill_between(
            x,
            [p.hdi_low for p in pts],
            [p.hdi_high for p in pts],
            alpha=0.25,
            color="C0",
            lw=0,
            label=BAND_LABEL,
        )
        ax.plot(x, mean, "o-", color="C0", ms=4, label="posterior mean")
        ax.set_ylabel(axis_label(q), fontsize="small")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="x-small", loc="best")
    axes[0].set_title(f"{site.label}: history", fontsize="medium")
    axes[-1].set_xlabel("session")
    fig.autofmt_xdate()
    return fig


def _fatigue_figure(site: SiteReport, f: FatigueCurve):
    fig = new_figure(width_in=6.4, height_in=3.4)
    ax = fig.add_subplot()
    t_min = np.asarray(f.time_s, dtype=float) / 60.0
    ax.fill_between(
        t_min, f.low, f.high, color="C1", alpha=0.25, lw=0, label=f"fitted curve, {BAND_LABEL}"
    )
    ax.plot(t_min, f.mean, color="C1", lw=1.6, label="fitted curve, posterior mean")
    ax.errorbar(
        np.asarray(f.observed_time_s, dtype=float) / 60.0,
        f.observed_mean,
        yerr=1.96 * np.asarray(f.observed_sd, dtype=float),
        fmt="o",
        color="k",
        ms=4,
        label="sessions (mean ± 1.96 sd)",
    )
    ax.set_xlabel("time [min]")
    ax.set_ylabel(axis_label(f.quantity))
    ax.set_title(f"{site.label}: fatigue and recovery", fontsize="medium")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="x-small")
    return fig


# ---------------------------------------------------------------------------
# HTML
# ---------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60em; margin: 2em auto; padding: 0 1em;
       color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
caption { text-align: left; font-weight: bold; padding-bottom: 0.3em; }
figure { margin: 1em 0; } img { max-width: 100%; height: auto; }
.above { color: #a40000; font-weight: bold; } .meta, figcaption, footer { color: #555; }
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: float | None, q: str | None = None, digits: int | None = None) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    d = digits if digits is not None else (QUANTITIES[q].digits if q in QUANTITIES else 3)
    return f"{x:.{d}f}"


def _table(caption: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f'<th scope="col">{_e(h)}</th>' for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>" for r in rows)
    return (
        f"<table><caption>{_e(caption)}</caption><thead><tr>{head}</tr></thead>"
        f"<tbody>{body}</tbody></table>"
    )


def _figure(fig, alt: str, caption: str) -> str:
    return (
        f'<figure><img src="data:image/png;base64,{_png(fig)}" alt="{_e(alt)}">'
        f"<figcaption>{_e(caption)}</figcaption></figure>"
    )


def _unit(q: str) -> str:
    u = QUANTITIES[q].unit if q in QUANTITIES else ""
    return f" [{u}]" if u else ""


def _site_html(k: int, site: SiteReport) -> str:
    parts = [f'<section id="site-{k}"><h2>{_e(site.label)}</h2>']
    if site.changes:
        items = []
        for c in site.changes:
            cls = ' class="above"' if c.exceeds_mdc else ""
            items.append(f"<li{cls}>{_e(describe_change(c))}</li>")
        parts.append("<ul>" + "".join(items) + "</ul>")
    for note in site.notes:
        parts.append(f"<p>{_e(note)}</p>")
    if any(len(p) for p in site.history.values()):
        parts.append(
            _figure(
                _history_figure(site),
                f"history of {site.label}",
                f"Posterior mean and {BAND_LABEL} of each session.",
            )
        )
        for q, pts in site.history.items():
            rows: list[Sequence[str]] = [
                (
                    _day(p.session),
                    _num(p.mean, q),
                    f"{_num(p.hdi_low, q)} to {_num(p.hdi_high, q)}",
                )
                for p in sorted(pts, key=lambda p: _when(p.session))
            ]
            if rows:
                parts.append(
                    _table(
                        f"History of {QUANTITIES[q].symbol if q in QUANTITIES else q}{_unit(q)}",
                        ["session", "mean", BAND_LABEL],
                        rows,
                    )
                )
    if site.changes:
        rows = [
            (
                f"{_meta(c.quantity).symbol}{_unit(c.quantity)}",
                _day(c.from_session),
                _day(c.to_session),
                _num(c.change.mean, c.quantity),
                f"{_num(c.change.hdi_low, c.quantity)} to {_num(c.change.hdi_high, c.quantity)}",
                _num(c.mdc95, c.quantity),
                "–" if c.exceeds_mdc is None else ("yes" if c.exceeds_mdc else "no"),
                _num(c.p_increase, digits=2),
            )
            for c in site.changes
        ]
        parts.append(
            _table(
                "Latest changes",
                [
                    "quantity",
                    "from",
                    "to",
                    "change",
                    BAND_LABEL,
                    "MDC95",
                    "above MDC",
                    "P(increase)",
                ],
                rows,
            )
        )
    if site.device:
        when = f" ({_day(site.device_session)})" if site.device_session else ""
        device_rows: list[Sequence[str]] = []
        for q, v in site.device.items():
            post = (
                (
                    f"{_num(v.posterior.mean, q)} [{_num(v.posterior.hdi_low, q)}, "
                    f"{_num(v.posterior.hdi_high, q)}]"
                )
                if v.posterior
                else "–"
            )
            name = QUANTITIES[q].symbol if q in QUANTITIES else q
            device_rows.append(
                (
                    f"{name}{_unit(q)}",
                    _num(v.mean, q),
                    _num(v.sd, q),
                    _num(v.cv_percent, digits=1),
                    post,
                )
            )
        parts.append(
            _table(
                f"Device parameters of the latest session{when}",
                [
                    "parameter",
                    "mean of taps",
                    "sd of taps",
                    "CV %",
                    f"posterior mean [{BAND_LABEL}]",
                ],
                device_rows,
            )
        )
    if site.fatigue is not None:
        f = site.fatigue
        parts.append(
            _figure(
                _fatigue_figure(site, f),
                f"fatigue curve of {site.label}",
                f"Fitted curve with its {BAND_LABEL}; sessions ± 1.96 sd.",
            )
        )
        rows = [
            (name, _num(s.mean), f"{_num(s.hdi_low)} to {_num(s.hdi_high)}")
            for name, s in f.parameters.items()
        ]
        parts.append(_table("Fatigue-curve parameters", ["parameter", "mean", BAND_LABEL], rows))
    parts.append("</section>")
    return "".join(parts)


def render_report(report: SubjectReport) -> str:
    """The report as one HTML5 document (figures embedded, no external resources)."""
    if not report.sites:
        raise InputError(
            "report",
            f"subject {report.subject!r} has no sites to report",
            "store or analyse at least one session of the subject",
        )
    lines = [
        f"<li>{_e(s.label)}: {_e(describe_change(c))}</li>"
        for s in report.sites
        for c in s.changes
    ]
    summary = ("<ul>" + "".join(lines) + "</ul>") if lines else "<p>No changes to report yet.</p>"
    notes = "".join(f"<p>{_e(n)}</p>" for n in report.notes)
    source = f" from {_e(report.source)}" if report.source else ""
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{_e(report.subject)}: '
        f"bayesmuscle report</title><style>{_STYLE}</style></head><body>"
        f"<h1>Subject {_e(report.subject)}</h1>"
        f'<p class="meta">Report written {date.today().isoformat()} by bayesmuscle '
        f"{_e(__version__)}{source}.</p>{notes}"
        f'<section id="summary"><h2>Summary</h2>{summary}</section>'
        + "".join(_site_html(k + 1, s) for k, s in enumerate(report.sites))
        + "<footer><p>HDI: highest-density interval of the posterior (95 %). MDC95: the "
        "smallest change of one person that exceeds the site's measurement error with 95 % "
        "confidence (1.96 √2 SEM); a change below it is not evidence of change, however "
        "narrow its interval.</p></footer></body></html>\n"
    )


def write_report(
    report: SubjectReport, out: str | Path, *, xlsx: str | Path | None = None
) -> Path:
    """Write the report's HTML file (atomically), and optionally its tables as xlsx.

    Parameters
    ----------
    report : SubjectReport
    out : str or path-like
        The ``.html`` file.
    xlsx : str or path-like, optional
        Also write :func:`write_report_xlsx` there (needs ``openpyxl``).

    Returns
    -------
    pathlib.Path
        The HTML file.
    """
    path = Path(out)
    text = render_report(report)
    try:
        atomic_write_text(path, text)
    except OSError as exc:
        raise InputError(
            str(path),
            f"cannot be written ({exc.strerror or exc})",
            "give a writable path ending .html",
        ) from None
    if xlsx is not None:
        write_report_xlsx(report, xlsx)
    return path


def write_report_xlsx(report: SubjectReport, out: str | Path) -> Path:
    """The report's tables as an xlsx workbook: sheets history, changes, device.

    Needs ``openpyxl`` (``pip install bayesmuscle[xlsx]``).
    """
    import pandas as pd

    try:
        import openpyxl  # noqa: F401
    except ImportError:
        raise InputError(
            "--xlsx", "writing xlsx needs openpyxl", "pip install openpyxl (or bayesmuscle[xlsx])"
        ) from None
    hist, changes, device = [], [], []
    for s in report.sites:
        for q, pts in s.history.items():
            hist += [
                {
                    "site": s.site,
                    "side": s.side,
                    "quantity": q,
                    "session": p.session,
                    "mean": p.mean,
                    "hdi95_low": p.hdi_low,
                    "hdi95_high": p.hdi_high,
                }
                for p in pts
            ]
        changes += [
            {
                "site": s.site,
                "side": s.side,
                "quantity": c.quantity,
                "from": c.from_session,
                "to": c.to_session,
                "change_mean": c.change.mean,
                "change_hdi95_low": c.change.hdi_low,
                "change_hdi95_high": c.change.hdi_high,
                "mdc95": c.mdc95,
                "above_mdc": c.exceeds_mdc,
                "p_increase": c.p_increase,
                "sentence": describe_change(c),
            }
            for c in s.changes
        ]
        for q, v in (s.device or {}).items():
            device.append(
                {
                    "site": s.site,
                    "side": s.side,
                    "session": s.device_session,
                    "parameter": q,
                    "mean": v.mean,
                    "sd": v.sd,
                    "cv_percent": v.cv_percent,
                }
            )
    path = Path(out)
    try:
        with pd.ExcelWriter(path, engine="openpyxl") as xw:
            for name, rows in (("history", hist), ("changes", changes), ("device", device)):
                pd.DataFrame(rows).to_excel(xw, sheet_name=name, index=False)
    except OSError as exc:
        raise InputError(
            str(path),
            f"cannot be written ({exc.strerror or exc})",
            "give a writable path ending .xlsx",
        ) from None
    return path
