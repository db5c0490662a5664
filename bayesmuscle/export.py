r"""The device-export path: muscle state from a myotonometer's per-tap F and D.

Users of the commercial devices have per-tap frequency F and decrement D, not the
raw signals. This module turns an export (:func:`~bayesmuscle.recording.
read_device_export`) into posteriors with the same models as the raw-signal path
(:mod:`bayesmuscle.inference.state`):

Conditions
    Taps are grouped into *conditions* (:data:`CONDITION_KEYS`): one subject, site
    (Object, Location, Side), State and Pattern, measured on one **date** (the
    measurement time's calendar date), in one measurement (Measurement ID) by one
    operator (an Operator/Rater/Examiner column) -- so a later visit is never
    pooled with an earlier one. Within a condition, a *multiscan* is a run of
    consecutive rows of the file (a new one starts where the Iteration number
    repeats), numbered 1, 2, ... in file order (:func:`assign_multiscans`).
    Each condition gets a hierarchical posterior of its decrement ``beta`` and
    damped frequency ``f`` with the tap-to-tap scatter estimated (Student-t, so one
    odd tap does not dominate), and ``Pi_d`` (its damping ratio, the muscle's
    ``Pi_d`` when the condition is the relaxed one); and, for each of the device's
    own quantities ``F_hz``, ``S_n_per_m``, ``D``, ``R_ms``, ``C``, the taps' mean,
    sd and CV % and the Student-t posterior of the condition's true mean
    (:func:`bayesmuscle.reliability.session.session_value`: normal taps, Jeffreys
    prior, the export's rounding as a floor of the scatter).

Pairs
    Wherever the user names a *reference* and a *loaded* condition of the same
    subject and site -- by State (``pair_by="state"``: State ``reference`` against
    State ``loaded``) or by Pattern (``pair_by="pattern"``: every Pattern containing
    the text ``reference`` against the Pattern with that text replaced by
    ``loaded``, e.g. ``"F. TLB Prone L2-3"`` against ``"F. TLB Sit. L2-3"``) -- the
    two-state model gives ``Pi_d``, ``Pi_T``, ``Pi_T_decrement`` and ``r_alpha``.
    The two conditions' rows of the table then come from that fit (each state's
    mean is free in the ``joint`` model, so this equals a separate fit up to the
    weak ``r_alpha`` prior). The partner is looked for on the same date (and in
    the same measurement where that is unique). A pair also reports ``delta_F_hz``
    and ``delta_S_n_per_m`` (loaded minus reference, posterior) and the posterior
    probabilities ``p_loaded_gt_reference_F_hz`` / ``_S_n_per_m``.

What is left out
    A condition with fewer than :data:`MIN_TAPS` taps cannot have its tap scatter
    estimated; it is listed in :attr:`ExportAnalysis.dropped` with the reason, and
    so is a pair whose condition has too few taps. A pairing the user asked for
    that matches no pair at all is an error naming the closest names in the file;
    so is an analysis with nothing left to analyse.

Assumptions (docs/physics.md section 4)
    D is the one-period logarithmic decrement ``ln(a_1/a_3)`` (the paper's beta);
    F is the damped frequency of the free oscillation. The only per-tap uncertainty
    is the export's rounding (D to 0.01, F to 0.1 Hz); the rest of the device's
    noise is part of the estimated tap scatter.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any, Literal, NamedTuple

import numpy as np

from ._parallel import local_pool
from ._random import RNGLike, as_generator, base_seed, labelled_seed
from .errors import InputError
from .inference.sampling import SamplerConfig, Summary, summarize
from .inference.state import (
    MODELS,
    STATE_SAMPLER_CONFIG,
    StatePrior,
    StateResult,
    analyze_condition,
    analyze_state,
    estimates_from_device,
)
from .model import complexes_from_decrements
from .recording import read_device_export
from .reliability.session import DEVICE_QUANTITIES, SessionValue, session_value
from .vocabulary import flatten_summaries

__all__ = [
    "CONDITION_KEYS",
    "DEVICE_QUANTITIES",
    "MIN_TAPS",
    "SITE_KEYS",
    "ExportAnalysis",
    "analyze_export",
    "assign_multiscans",
    "condition_keys",
    "find_pairs",
    "shared_alpha_check",
]

#: Columns that define one condition (module docstring); absent columns count as "".
CONDITION_KEYS = (
    "subject",
    "object",
    "location",
    "side",
    "state",
    "pattern",
    "date",
    "measurement_id",
    "operator",
)
#: The columns of a site of one subject (what a reference/loaded pair shares).
SITE_KEYS = ("subject", "object", "location", "side")
#: Taps a condition needs (the tap scatter is estimated).
MIN_TAPS = 2
#: Device quantities whose loaded-minus-reference difference a pair reports.
_PAIR_DELTAS = ("F_hz", "S_n_per_m")
#: Posterior draws behind a pair's ``delta_*`` summaries and probabilities.
_PAIR_DRAWS = 20000


class ExportAnalysis(NamedTuple):
    """Posteriors of a device export.

    Attributes
    ----------
    conditions : pandas.DataFrame
        One row per condition: the :data:`CONDITION_KEYS`, ``n_taps``,
        ``n_multiscans``, the raw means ``D_mean`` and ``F_mean`` (the device-style
        answer), and ``beta_*``, ``f_hz_*``, ``n_*`` (damping ratio) and ``Pi_d_*``
        (``mean``, ``sd``, ``hdi95_low``, ``hdi95_high``; ``Pi_d`` only for a
        relaxed or reference condition, else NaN), ``scatter_n``/``scatter_omega``
        (posterior mean tap scatter, log scale), ``converged`` and ``paired``
        (whether the row comes from a pair); for each device quantity ``Q`` of
        :data:`DEVICE_QUANTITIES` (NaN where the export lacks it): ``Q_mean``,
        ``Q_sd``, ``Q_cv_percent`` (of the taps) and ``Q_posterior_mean``,
        ``Q_posterior_sd``, ``Q_posterior_hdi95_low``, ``Q_posterior_hdi95_high``.
    pairs : pandas.DataFrame
        One row per reference/loaded pair: subject, site, date, measurement and
        operator of the reference, the two conditions, ``Pi_d_*``, ``Pi_T_*``,
        ``Pi_T_decrement_*``, ``r_alpha_*``, the device-style ``Pi_T_device``
        (mean D of each condition through eq. 20 in exact form), ``delta_F_hz_*``,
        ``delta_S_n_per_m_*``, ``p_loaded_gt_reference_F_hz``,
        ``p_loaded_gt_reference_S_n_per_m`` and ``converged``.
    model : str
        The two-state model used for the pairs.
    results : dict
        The :class:`~bayesmuscle.inference.state.StateResult` of every fit, keyed by
        condition key tuple (conditions) or ``(reference key, loaded key)`` (pairs).
    dropped : tuple of dict
        What was left out and why: ``{"what": "condition" | "pair", "key": {...},
        "n_taps": .., "reason": ..}``.
    notes : tuple of str
        What the user should know (an encoding guessed, dates read day-first,
        conditions measured on several dates, references without a partner).
    device : mapping
        ``{condition key: {quantity: SessionValue}}``.
    pair_keys : tuple of (tuple, tuple)
        The condition keys of each row of ``pairs`` (reference, loaded).
    multiscans : mapping
        ``{condition key: {quantity: [(multiscan, mean, var, n_taps), ...]}}``: each
        multiscan's tap mean and variance (ddof 1; NaN with one tap).
    source : mapping
        How the file was read (``source``, ``sha256`` of its bytes, ``encoding``,
        ``date_order``, ``resolution``; empty for a table made by hand).
    """

    conditions: Any
    pairs: Any
    model: str
    results: dict
    dropped: tuple = ()
    notes: tuple = ()
    device: Mapping = MappingProxyType({})
    pair_keys: tuple = ()
    multiscans: Mapping = MappingProxyType({})
    source: Mapping = MappingProxyType({})

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly: ``{"model", "conditions", "pairs", "dropped", "notes"}``."""
        return {
            "model": self.model,
            "conditions": _records(self.conditions),
            "pairs": _records(self.pairs),
            "dropped": [dict(d) for d in self.dropped],
            "notes": list(self.notes),
        }


def _records(df) -> list[dict[str, Any]]:
    out = []
    for row in df.to_dict(orient="records"):
        out.append({k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()})
    return out


def condition_keys(df):
    """``df`` with every :data:`CONDITION_KEYS` column present as text ("" if missing)."""
    for col in CONDITION_KEYS:
        if col not in df.columns:
            df = df.assign(**{col: ""})
    return df.assign(**{c: df[c].fillna("").astype(str).str.strip() for c in CONDITION_KEYS})


def assign_multiscans(df):
    """Number the multiscans of every condition (a ``multiscan`` column, 1, 2, ...).

    A multiscan is a run of consecutive rows (in file order, the ``row`` column if
    present) of one condition; a new one starts where the run's Iteration number
    repeats. A ``multiscan`` column already present is kept.

    Parameters
    ----------
    df : pandas.DataFrame
        A table from :func:`~bayesmuscle.recording.read_device_export` (condition
        columns as from :func:`condition_keys`).

    Returns
    -------
    pandas.DataFrame
    """
    if "multiscan" in df.columns:
        return df
    order = np.argsort(df["row"].to_numpy(), kind="stable") if "row" in df else range(len(df))
    keys = list(df[list(CONDITION_KEYS)].itertuples(index=False, name=None))
    its = df["iteration"].tolist() if "iteration" in df else [None] * len(df)
    count: dict[tuple, int] = defaultdict(int)
    out = np.zeros(len(df), dtype=int)
    prev, seen = None, set[Any]()
    for i in order:
        key, it = keys[i], its[i]
        repeated = it is not None and it == it and it in seen  # NaN != NaN
        if key != prev or repeated:
            count[key] += 1
            prev, seen = key, set()
        seen.add(it)
        out[i] = count[key]
    return df.assign(multiscan=out)


def _close(value: str, known: Sequence[str]) -> str:
    """`` (did you mean 'X'?)`` for the closest known name, else ``""``."""
    lower = {k.lower(): k for k in known}
    hit = lower.get(value.lower())
    close = [hit] if hit else difflib.get_close_matches(value, list(known), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _match_pairs(df, pair_by, reference, loaded):
    """Pairs, and the reference keys without a partner (module docstring, "Pairs")."""
    if pair_by not in ("state", "pattern"):
        raise ValueError("pair_by must be 'state', 'pattern' or None")
    if not reference or not loaded or reference == loaded:
        raise InputError(
            "pairing",
            "a reference and a different loaded condition are needed",
            "give --reference and --loaded (e.g. --pair-by pattern --reference Prone "
            "--loaded Sit.)",
        )
    keys = sorted({tuple(k) for k in df[list(CONDITION_KEYS)].itertuples(index=False)})
    keyset = set(keys)
    idx = CONDITION_KEYS.index(pair_by)
    mid = CONDITION_KEYS.index("measurement_id")
    loose = defaultdict(list)  # the key without its measurement id -> keys
    for k in keys:
        loose[(*k[:mid], *k[mid + 1 :])].append(k)
    pairs: list[tuple[Any, Any]] = []
    unmatched: list[Any] = []
    for key in keys:
        value = key[idx]
        if pair_by == "state":
            if value != reference:
                continue
            partner_value = loaded
        else:
            if reference not in value:
                continue
            partner_value = value.replace(reference, loaded)
        partner = (*key[:idx], partner_value, *key[idx + 1 :])
        found: tuple[Any, ...] | None = partner
        if partner not in keyset:
            near = loose.get((*partner[:mid], *partner[mid + 1 :]), [])
            found = near[0] if len(near) == 1 else None
        if found is None:
            unmatched.append(key)
        else:
            pairs.append((key, found))
    return pairs, unmatched


def find_pairs(
    df,
    pair_by: Literal["state", "pattern"] | None,
    reference: str | None,
    loaded: str | None,
) -> list[tuple[tuple, tuple]]:
    """Reference/loaded condition pairs of the same subject, site and date.

    Parameters
    ----------
    df : pandas.DataFrame
        A table from :func:`~bayesmuscle.recording.read_device_export`.
    pair_by : {"state", "pattern"} or None
        How conditions are paired (module docstring); ``None``: no pairs.
    reference, loaded : str
        The reference and loaded State names, or the Pattern texts to swap.

    Returns
    -------
    list of (tuple, tuple)
        Condition keys (values of :data:`CONDITION_KEYS`), reference first.
    """
    if pair_by is None:
        return []
    return _match_pairs(condition_keys(df), pair_by, reference, loaded)[0]


def _no_pairs(df, pair_by, reference, loaded, unmatched) -> InputError:
    """The error for a pairing that matches nothing, with the closest names."""
    col = "State" if pair_by == "state" else "Pattern"
    values = sorted(set(df[pair_by]))
    more = f" and {len(values) - 12} more" if len(values) > 12 else ""
    listed = ", ".join(repr(v) for v in values[:12]) + more
    if not unmatched:
        how = "" if pair_by == "state" else " contains"
        problem = (
            f"no {col}{how} {reference!r}{_close(reference, values)}; the export's "
            f"{col}s: {listed}"
        )
    else:
        ref = unmatched[0][CONDITION_KEYS.index(pair_by)]
        want = loaded if pair_by == "state" else ref.replace(reference, loaded)
        problem = (
            f"no {col} {want!r} to pair with {ref!r} (the reference with "
            f"{reference!r} replaced by {loaded!r}){_close(want, values)}; the "
            f"export's {col}s: {listed}"
        )
    return InputError(
        f"pairing by {pair_by} ({reference!r} -> {loaded!r})",
        problem,
        "give --reference and --loaded exactly as the export writes them (case and "
        "punctuation count)",
    )


def _fit_pair(args) -> StateResult:
    ref, load, model, prior, config, rng = args
    return analyze_state(ref, load, model=model, prior=prior, config=config, rng=rng)


def _fit_condition(args) -> StateResult:
    taps, prior, config, rng = args
    return analyze_condition(taps, prior=prior, config=config, rng=rng)


def _label(key: Sequence[str]) -> str:
    """A readable name of a condition key (its non-empty fields)."""
    return " ".join(v for v in key if v)


def _key_dict(key: Sequence[str]) -> dict[str, str]:
    return dict(zip(CONDITION_KEYS, key, strict=True))


def _read_notes(df) -> list[str]:
    notes = []
    src = df.attrs.get("source", "export")
    if df.attrs.get("encoding_guessed"):
        notes.append(
            f"{src} is not UTF-8: read as {df.attrs['encoding']} (a guess from its "
            "letters; give --encoding to choose)"
        )
    if df.attrs.get("date_order") in ("day-first", "month-first"):
        notes.append(f"dates of {src} read {df.attrs['date_order']}")
    return notes


def _date_notes(df) -> list[str]:
    """Conditions (apart from the date) measured on several dates: kept apart, said so."""
    rest = [k for k in CONDITION_KEYS if k != "date"]
    dates = df.groupby(rest, sort=True)["date"].agg(lambda s: sorted(set(s)))
    many = dates[dates.map(len) > 1]
    if many.empty:
        return []
    key, first = many.index[0], many.iloc[0]
    return [
        f"{len(many)} condition(s) were measured on several dates and are analysed once "
        f"per date (e.g. {_label(key)}: {', '.join(d or 'no date' for d in first)})"
    ]


def analyze_export(
    export,
    *,
    pair_by: Literal["state", "pattern"] | None = None,
    reference: str | None = None,
    loaded: str | None = None,
    model: str = "joint",
    prior: StatePrior | None = None,
    config: SamplerConfig | None = None,
    select: Callable[[Any], Any] | None = None,
    workers: int = 1,
    encoding: str | None = None,
    dayfirst: bool | None = None,
    singles: bool = True,
    fit: bool = True,
    progress: bool | None = None,
    rng: RNGLike = None,
) -> ExportAnalysis:
    """Analyse a device export: per-condition posteriors and reference/loaded pairs.

    Parameters
    ----------
    export : str, path-like or pandas.DataFrame
        The export file, or a table from :func:`~bayesmuscle.recording.
        read_device_export`.
    pair_by : {"state", "pattern"}, optional
        How to pair conditions (module docstring). Default: by State with
        ``reference="Relaxed"`` when the export has more than one State, else none.
    reference, loaded : str, optional
        Reference and loaded State names or Pattern texts.
    model : {"joint", "shared", "decrement"}, default "joint"
        Two-state model of the pairs.
    prior : StatePrior, optional
    config : SamplerConfig, optional
        emcee settings of every fit.
    select : callable, optional
        ``select(df) -> df`` filtering the taps first (e.g. one subject).
    workers : int, default 1
        Processes for the fits (results do not depend on it).
    encoding, dayfirst : optional
        How to read the file (:func:`~bayesmuscle.recording.read_device_export`).
    singles : bool, default True
        Also fit the conditions without a pair (``False``: only the pairs).
    fit : bool, default True
        ``False``: only the device's own quantities of every condition (closed form,
        fast): no decrement/frequency posteriors (NaN columns), no pairs.
    progress : bool or None, default None
        A progress bar over the fits on stderr; ``None``: only when stderr is a
        terminal. The fits' own sampler bars are off.
    rng : numpy.random.Generator, int or None
        With an int seed, each fit's seed is :func:`~bayesmuscle._random.labelled_seed`
        of it and the fit's condition keys, so a pair's numbers do not depend on which
        other conditions were selected.

    Returns
    -------
    ExportAnalysis

    Raises
    ------
    InputError
        A bad file; no taps selected; a pairing that was asked for and matches no
        pair (with the closest names); nothing left to analyse (every condition
        with fewer than :data:`MIN_TAPS` taps).
    """
    import pandas as pd

    if model not in MODELS:
        raise ValueError(f"model must be one of {', '.join(MODELS)}")
    df = (
        export
        if isinstance(export, pd.DataFrame)
        else read_device_export(export, encoding=encoding, dayfirst=dayfirst)
    )
    source = df.attrs.get("source", "export")
    notes = _read_notes(df)
    if select is not None:
        df = select(df)
    if len(df) == 0:
        raise InputError(source, "no taps selected", "check the filters")
    df = assign_multiscans(condition_keys(df))
    notes += _date_notes(df)
    explicit = fit and (pair_by is not None or reference is not None or loaded is not None)
    if fit and not explicit and df["state"].nunique() > 1:
        pair_by, reference = "state", "Relaxed"
        loaded = next(s for s in sorted(df["state"].unique()) if s != reference)
    pairs: list = []
    if pair_by is not None or explicit:
        pairs, unmatched = _match_pairs(df, pair_by or "state", reference, loaded)
        if not pairs and explicit:
            raise _no_pairs(df, pair_by or "state", reference, loaded, unmatched)
        if not pairs:
            notes.append(
                f"no State {reference!r} to pair by state: every condition is "
                "analysed alone (give --pair-by, --reference and --loaded)"
            )
        elif unmatched:
            notes.append(
                f"{len(unmatched)} reference condition(s) have no loaded partner on "
                f"the same date and are analysed alone (e.g. "
                f"{_label(unmatched[0])})"
            )
    groups = {tuple(k): g for k, g in df.groupby(list(CONDITION_KEYS), sort=True)}
    dropped = _too_few(groups, pairs)
    few = {tuple(d["key"].values()) for d in dropped if d["what"] == "condition"}
    pairs = [p for p in pairs if p[0] not in few and p[1] not in few]
    paired = {k for pair in pairs for k in pair}
    singles_ = [k for k in groups if k not in paired and k not in few]
    if not pairs and not singles_:
        raise InputError(
            source,
            f"nothing to analyse: every one of the {len(groups)} condition(s) has fewer than "
            f"{MIN_TAPS} taps (a condition is a subject, site, State, Pattern and date; "
            f"e.g. {_label(next(iter(groups)))} has {len(next(iter(groups.values())))})",
            f"export whole multiscans (at least {MIN_TAPS} taps of each condition)",
        )
    resolution = df.attrs.get("resolution", {})
    device = {k: _device_values(g, resolution) for k, g in groups.items() if k not in few}
    multiscans = _multiscan_stats_by_condition(df, [k for k in groups if k not in few])

    def taps(key):
        g = groups[key]
        rows = g["row"] if "row" in g else range(len(g))
        return estimates_from_device(g["D"], g["F_hz"], [f"row {r}" for r in rows])

    # one seed per fit from the base seed and the fit's names: a pair's numbers do not
    # depend on which other conditions were selected
    base = base_seed(rng)
    # the export's bar is the progress: the fits' own sampler bars are off
    config = dataclasses.replace(config or STATE_SAMPLER_CONFIG, progress=False)
    jobs_p = [
        (taps(r), taps(t), model, prior, config, labelled_seed(base, "pair", *r, *t))
        for r, t in pairs
    ]
    singles_ = singles_ if singles and fit else []
    jobs_s = [(taps(k), prior, config, labelled_seed(base, "condition", *k)) for k in singles_]
    res_p, res_s = _run_fits(jobs_p, jobs_s, workers, progress)
    results: dict = {}
    cond_rows, pair_rows = [], []
    for (ref, load), res in zip(pairs, res_p, strict=True):
        results[(ref, load)] = res
        pair_rows.append(
            _pair_row(
                ref, load, res, groups, device, labelled_seed(base, "device pair", *ref, *load)
            )
        )
        for key, (b, f) in ((ref, ("beta_0", "f0_hz")), (load, ("beta", "f_hz"))):
            if key not in results:
                results[key] = res
                cond_rows.append(
                    _condition_row(key, groups[key], res, b, f, key == ref, device[key])
                )
    for key, res in zip(singles_, res_s, strict=True):
        results[key] = res
        cond_rows.append(
            _condition_row(key, groups[key], res, "beta_0", "f0_hz", False, device[key])
        )
    if not fit:
        cond_rows = [_condition_row(k, groups[k], None, "", "", False, device[k]) for k in device]
    conditions = pd.DataFrame(cond_rows)
    if len(conditions):
        conditions = conditions.sort_values(list(CONDITION_KEYS)).reset_index(drop=True)
    if dropped:
        notes.append(
            f"{len(dropped)} condition(s) or pair(s) left out (fewer than {MIN_TAPS} "
            f"taps): see 'dropped'"
        )
    return ExportAnalysis(
        conditions,
        pd.DataFrame(pair_rows),
        model,
        results,
        tuple(dropped),
        tuple(notes),
        MappingProxyType(device),
        tuple(pairs),
        MappingProxyType(multiscans),
        MappingProxyType(
            {
                k: df.attrs[k]
                for k in ("source", "sha256", "encoding", "date_order", "resolution")
                if k in df.attrs
            }
        ),
    )


def _run_fits(jobs_p: list, jobs_s: list, workers: int, progress: bool | None):
    """The pair and single-condition fits, in ``workers`` processes, with a progress bar."""
    from tqdm.auto import tqdm

    show = sys.stderr.isatty() if progress is None else bool(progress)
    n = len(jobs_p) + len(jobs_s)
    bar = tqdm(
        total=n,
        desc="export fits",
        unit="fit",
        disable=not show or n == 0,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    with bar:
        if workers > 1 and n > 1:
            # fork: the workers start at once with everything imported (spawn would
            # import the stack anew in each); BLAS is limited to one thread as in batches
            with local_pool(workers, start_method="fork") as ex:
                res_p = _collect(ex.map(_fit_pair, jobs_p, chunksize=2), bar)
                res_s = _collect(ex.map(_fit_condition, jobs_s, chunksize=2), bar)
        else:
            res_p = _collect(map(_fit_pair, jobs_p), bar)
            res_s = _collect(map(_fit_condition, jobs_s), bar)
    return res_p, res_s


def _collect(results, bar) -> list:
    out = []
    for r in results:
        out.append(r)
        bar.update(1)
    return out


def _too_few(groups: Mapping[tuple, Any], pairs: Sequence[tuple]) -> list[dict[str, Any]]:
    """The conditions (and pairs) with fewer than MIN_TAPS taps, with the reason."""
    out = []
    for key, g in groups.items():
        if len(g) < MIN_TAPS:
            out.append(
                {
                    "what": "condition",
                    "key": _key_dict(key),
                    "n_taps": len(g),
                    "reason": f"{len(g)} tap(s): at least {MIN_TAPS} are needed to "
                    "estimate the tap scatter",
                }
            )
    for ref, load in pairs:
        short = [k for k in (ref, load) if len(groups[k]) < MIN_TAPS]
        if short:
            out.append(
                {
                    "what": "pair",
                    "key": _key_dict(ref),
                    "loaded": _key_dict(load),
                    "n_taps": [len(groups[ref]), len(groups[load])],
                    "reason": f"its {'reference' if short[0] == ref else 'loaded'} "
                    f"condition has fewer than {MIN_TAPS} taps",
                }
            )
    return out


def _multiscan_stats_by_condition(df, keys) -> dict[tuple, dict[str, list]]:
    """Each multiscan's ``(number, mean, var, n_taps)`` per device quantity and condition.

    One ``groupby`` over (condition, multiscan) for all conditions in ``keys``: one per
    condition costs pandas' overhead hundreds of times in an export.
    """
    wanted = set(keys)
    out: dict[tuple, dict[str, list]] = {k: {} for k in keys}
    by = [*CONDITION_KEYS, "multiscan"]
    for q in DEVICE_QUANTITIES:
        if q not in df.columns:
            continue
        st = df[np.isfinite(df[q])].groupby(by, sort=True)[q].agg(["mean", "var", "count"])
        for k in keys:
            out[k][q] = []
        for idx, mean, var, count in zip(
            st.index, st["mean"], st["var"], st["count"], strict=True
        ):
            key = tuple(idx[:-1])
            if key in wanted:
                out[key][q].append((int(idx[-1]), float(mean), float(var), int(count)))
    return out


def _device_values(g, resolution: Mapping[str, float]) -> dict[str, SessionValue]:
    """The :class:`SessionValue` of each device quantity the export has."""
    return {
        q: session_value(q, g[q], g["multiscan"], resolution=resolution.get(q))
        for q in DEVICE_QUANTITIES
        if q in g.columns
    }


def shared_alpha_check(pairs) -> dict[str, Any]:
    """What the pairs say about the paper's shared-decay-rate assumption.

    Parameters
    ----------
    pairs : pandas.DataFrame
        :attr:`ExportAnalysis.pairs`.

    Returns
    -------
    dict
        ``n_pairs``; the median over pairs of ``r_alpha``, ``Pi_T`` (from
        frequencies), ``Pi_T_decrement`` and ``Pi_T_device``; and the fraction of
        pairs whose 95 % interval of ``r_alpha`` excludes 1 (``r_alpha_ne_1``),
        above 1 (``r_alpha_gt_1``).
    """
    if len(pairs) == 0:
        return {"n_pairs": 0}
    lo, hi = pairs["r_alpha_hdi95_low"], pairs["r_alpha_hdi95_high"]
    return {
        "n_pairs": len(pairs),
        "median_r_alpha": float(pairs["r_alpha_mean"].median()),
        "median_Pi_T": float(pairs["Pi_T_mean"].median()),
        "median_Pi_T_decrement": float(pairs["Pi_T_decrement_mean"].median()),
        "median_Pi_T_device": float(pairs["Pi_T_device"].median()),
        "r_alpha_ne_1": float(((lo > 1) | (hi < 1)).mean()),
        "r_alpha_gt_1": float((lo > 1).mean()),
    }


def _summary_cols(prefix: str, s: Summary) -> dict[str, float]:
    """``{prefix}_mean``, ``_sd``, ``_hdi95_low``, ``_hdi95_high`` of a summary."""
    return flatten_summaries({prefix: s}, (prefix,), missing=math.nan)  # type: ignore[return-value]


_NAN_SUMMARY = Summary(math.nan, math.nan, math.nan, math.nan)


def _device_cols(values: Mapping[str, SessionValue]) -> dict[str, float]:
    row: dict[str, float] = {}
    for q in DEVICE_QUANTITIES:
        v = values.get(q)
        row.update(
            {
                f"{q}_mean": v.mean if v else math.nan,
                f"{q}_sd": v.sd if v else math.nan,
                f"{q}_cv_percent": v.cv_percent if v else math.nan,
            }
        )
        row.update(_summary_cols(f"{q}_posterior", v.posterior if v else _NAN_SUMMARY))
    return row


def _condition_row(
    key,
    g,
    res: StateResult | None,
    beta: str,
    f: str,
    is_ref: bool,
    device: Mapping[str, SessionValue],
) -> dict:
    row: dict[str, Any] = dict(zip(CONDITION_KEYS, key, strict=True))
    row.update(
        {
            "n_taps": len(g),
            "n_multiscans": int(g["multiscan"].nunique()),
            "D_mean": float(g["D"].mean()),
            "F_mean": float(g["F_hz"].mean()),
        }
    )
    if res is None:  # device quantities only
        for name in ("beta", "f_hz", "n", "Pi_d"):
            row.update(_summary_cols(name, _NAN_SUMMARY))
        row.update(
            {
                "scatter_n": math.nan,
                "scatter_omega": math.nan,
                "converged": True,
                "paired": False,
                "role": "",
            }
        )
        row.update(_device_cols(device))
        return row
    s = res.summaries
    row.update(_summary_cols("beta", s[beta]))
    row.update(_summary_cols("f_hz", s[f]))
    n = s["n_0" if beta == "beta_0" else "n"]
    row.update(_summary_cols("n", n))
    # Pi_d is the relaxed state's damping ratio: a pair's reference, or a relaxed single
    relaxed = is_ref or (
        res.model == "single" and str(key[CONDITION_KEYS.index("state")]).lower() == "relaxed"
    )
    row.update(_summary_cols("Pi_d", n if relaxed else _NAN_SUMMARY))
    post = res.idata.posterior
    suffix = "relaxed" if beta == "beta_0" else "tensed"
    row["scatter_n"] = float(post[f"sigma_n_{suffix}"].mean())
    row["scatter_omega"] = float(post[f"sigma_omega_{suffix}"].mean())
    row["converged"] = bool(res.converged)
    row["paired"] = res.model != "single"
    row["role"] = "reference" if is_ref else ("loaded" if res.model != "single" else "")
    row.update(_device_cols(device))
    return row


def _pair_row(ref: Sequence, load: Sequence, res: StateResult, groups, device, seed) -> dict:
    k = _key_dict(ref)
    row: dict[str, Any] = {c: k[c] for c in (*SITE_KEYS, "date", "measurement_id", "operator")}
    lk = _key_dict(load)
    row.update(
        {
            "reference_state": k["state"],
            "reference_pattern": k["pattern"],
            "loaded_state": lk["state"],
            "loaded_pattern": lk["pattern"],
            "n_taps_reference": len(groups[tuple(ref)]),
            "n_taps_loaded": len(groups[tuple(load)]),
        }
    )
    for name in ("Pi_d", "Pi_T", "Pi_T_decrement", "Pi_T_frequency", "r_alpha"):
        row.update(_summary_cols(name, res.summaries[name]))
    d0 = float(groups[tuple(ref)]["D"].mean())
    d1 = float(groups[tuple(load)]["D"].mean())
    row["Pi_T_device"] = float(complexes_from_decrements(d0, d1)[1])
    gens = as_generator(seed).spawn(2 * len(_PAIR_DELTAS))
    for i, q in enumerate(_PAIR_DELTAS):
        a, b = device[tuple(ref)].get(q), device[tuple(load)].get(q)
        if a is None or b is None or not (a.dof > 0 and b.dof > 0):
            row.update(_summary_cols(f"delta_{q}", _NAN_SUMMARY))
            row[f"p_loaded_gt_reference_{q}"] = math.nan
            continue
        diff = b.draws(_PAIR_DRAWS, gens[2 * i + 1]) - a.draws(_PAIR_DRAWS, gens[2 * i])
        row.update(_summary_cols(f"delta_{q}", summarize(diff)))
        row[f"p_loaded_gt_reference_{q}"] = float(np.mean(diff > 0))
    row["converged"] = bool(res.converged)
    return row
