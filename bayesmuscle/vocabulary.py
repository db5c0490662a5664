r"""One name per quantity: the state words, the summary columns, renamed names.

Why a module of its own: tables (the store's CSV, a batch's ``results.csv``, the
device-export tables), posterior files (netCDF) and Python results name the same
quantities, and they must name them the same way. The names are listed in
``DEVELOPING.md`` (vocabulary table); this module holds the ones code needs:

* the state words of the three places that take a tap's state
  (:data:`MULTISCAN_STATES`, :data:`PROBE_MANIFEST_STATES`, :data:`STORED_STATES`);
* the summary columns of a muscle-state analysis (:data:`STATE_SUMMARY_COLUMNS`)
  and :func:`flatten_summaries`, the one way a summary becomes table columns
  (``<name>_mean``, ``<name>_sd``, ``<name>_hdi95_low``, ``<name>_hdi95_high``);
* names given up for the vocabulary's (:data:`RENAMED_VARIABLES`), so that
  posterior files written before are still read.

The relaxed state carries the index 0 of the seed paper (:math:`\beta_0`,
:math:`f_0`, :math:`n_0`), the tensed state none; a frequency carries its unit:
``beta_0``, ``f0_hz``, ``n_0`` (relaxed) and ``beta``, ``f_hz``, ``n`` (tensed).
``f0_hz`` is the name :class:`~bayesmuscle.model.MuscleState`, the priors and the
command line's ``--f0-hz`` already used. The command line's JSON objects nest the
same quantities by state instead (``relaxed.beta``, ``relaxed.f_hz``,
``tensed.beta``, ``tensed.f_hz``).

Nothing here imports the rest of the package.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "MULTISCAN_STATES",
    "PROBE",
    "PROBE_MANIFEST_STATES",
    "RELAXED",
    "RENAMED_VARIABLES",
    "STATE_SUMMARY_COLUMNS",
    "STORED_STATES",
    "SUMMARY_STATS",
    "TENSED",
    "canonical_variable",
    "flatten_summaries",
    "rename_variables",
    "summary_columns",
    "summary_frame",
    "variable_spellings",
]

#: The state words.
RELAXED, TENSED, PROBE = "relaxed", "tensed", "probe"
#: States of a multiscan analysis (a batch manifest's ``state`` column).
MULTISCAN_STATES: tuple[str, ...] = (RELAXED, TENSED)
#: States of a fatigue protocol's ``MANIFEST.csv`` (reference taps, probes).
PROBE_MANIFEST_STATES: tuple[str, ...] = (RELAXED, PROBE)
#: States a tap stored in a store may have.
STORED_STATES: tuple[str, ...] = (RELAXED, TENSED, PROBE)

#: Posterior variables renamed to the vocabulary: old name -> name now.
RENAMED_VARIABLES: Mapping[str, str] = {"f_0": "f0_hz", "f": "f_hz"}

#: The statistics of a summary in a table, in column order.
SUMMARY_STATS: tuple[str, ...] = ("mean", "sd", "hdi95_low", "hdi95_high")

#: Summaries of a muscle-state analysis in tables: (column prefix, path into the
#: JSON object of ``StateResult.to_dict()``).
STATE_SUMMARY_COLUMNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Pi_d", ("Pi_d",)),
    ("Pi_T", ("Pi_T",)),
    ("Pi_T_decrement", ("Pi_T_decrement",)),
    ("Pi_T_frequency", ("Pi_T_frequency",)),
    ("r_alpha", ("r_alpha",)),
    ("beta_0", (RELAXED, "beta")),
    ("f0_hz", (RELAXED, "f_hz")),
    ("beta", (TENSED, "beta")),
    ("f_hz", (TENSED, "f_hz")),
)


def canonical_variable(name: str) -> str:
    """The vocabulary's name of a posterior variable (``"f_0"`` -> ``"f0_hz"``)."""
    return RENAMED_VARIABLES.get(name, name)


def variable_spellings(name: str) -> tuple[str, ...]:
    """Every name a posterior variable has had, the vocabulary's first."""
    new = canonical_variable(name)
    return (new, *(old for old, n in RENAMED_VARIABLES.items() if n == new))


def rename_variables(dataset: Any) -> Any:
    """An xarray ``Dataset`` with renamed variables under their vocabulary names."""
    old = {k: v for k, v in RENAMED_VARIABLES.items() if k in dataset.data_vars}
    return dataset.rename(old) if old and not any(v in dataset for v in old.values()) else dataset


def summary_columns(prefix: str) -> list[str]:
    """``[prefix_mean, prefix_sd, prefix_hdi95_low, prefix_hdi95_high]``."""
    return [f"{prefix}_{s}" for s in SUMMARY_STATS]


def _stats(s: Any) -> tuple[Any, Any, Any, Any] | None:
    """(mean, sd, low, high) of a ``Summary``, a JSON summary or ``None``."""
    if s is None:
        return None
    if isinstance(s, Mapping):
        lo, hi = s.get("hdi95") or (None, None)
        return s.get("mean"), s.get("sd"), lo, hi
    return s.mean, s.sd, s.hdi_low, s.hdi_high


def flatten_summaries(
    summaries: Mapping[str, Any],
    columns: Sequence[str | tuple[str, Sequence[str]]] = STATE_SUMMARY_COLUMNS,
    *,
    missing: float | None = None,
) -> dict[str, float | None]:
    """Table columns of posterior summaries, four per quantity.

    Parameters
    ----------
    summaries : mapping
        Summaries by name: ``Summary`` objects
        (:class:`bayesmuscle.inference.sampling.Summary`) or JSON summaries
        ``{"mean": .., "sd": .., "hdi95": [low, high]}``, possibly nested
        (``StateResult.to_dict()``).
    columns : sequence of str or (str, sequence of str)
        The column prefixes, each with the path of keys to its summary (a plain
        prefix is its own path). Default :data:`STATE_SUMMARY_COLUMNS`.
    missing : float or None, default None
        The value of a column whose summary (or statistic) is absent.

    Returns
    -------
    dict of str to float or None
        ``{prefix}_{stat}`` for every prefix and stat of :data:`SUMMARY_STATS`, in
        that order.
    """
    row: dict[str, float | None] = {}
    for col in columns:
        prefix, path = (col, (col,)) if isinstance(col, str) else col
        d: Any = summaries
        for key in path:
            d = d.get(key) if isinstance(d, Mapping) else None
        values = _stats(d) or (None,) * 4
        for stat, v in zip(SUMMARY_STATS, values, strict=True):
            row[f"{prefix}_{stat}"] = missing if v is None else float(v)
    return row


def summary_frame(summaries: Mapping[str, Any]) -> Any:
    """A result's summaries as a table, one row per quantity.

    Parameters
    ----------
    summaries : mapping of str to Summary
        ``Summary`` objects or JSON summaries by quantity (``None`` for a quantity
        without one gives a row of NaN).

    Returns
    -------
    pandas.DataFrame
        Index ``quantity``; columns ``mean``, ``sd``, ``hdi95_low``, ``hdi95_high``
        (:data:`SUMMARY_STATS`), in the quantities' units.
    """
    import pandas as pd

    rows = [
        [math.nan if v is None else float(v) for v in (_stats(s) or (None,) * 4)]
        for s in summaries.values()
    ]
    index = pd.Index(list(summaries), name="quantity")
    return pd.DataFrame(rows, index=index, columns=list(SUMMARY_STATS), dtype=float)
