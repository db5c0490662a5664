"""The store: one SQLite database of subjects, muscles, sessions, taps and analyses.

Researchers follow the same muscles session after session. The store keeps every
tap and every analysis in one SQLite file (standard library :mod:`sqlite3`) and the
netCDF posterior of each analysis in a folder beside it, and answers "has this
muscle's state really changed?" from the stored draws.

One module per job (imports point down the list):

* :mod:`~bayesmuscle.store.schema` -- the tables, the first schema as released and
  the migrations (:data:`SCHEMA_VERSION`);
* :mod:`~bayesmuscle.store.connection` -- opening a store (identity checks,
  migration, WAL, located errors), transactions, :func:`init_store`,
  :func:`store_info`, the posteriors folder;
* :mod:`~bayesmuscle.store.names` -- names, sides, session times and the rows they
  identify;
* :mod:`~bayesmuscle.store.sessions` -- tap files (:func:`read_tap_file`) and
  adding a session with its analysis (:func:`add_session`, or
  :func:`store_analysis` with an analysis already made);
* :mod:`~bayesmuscle.store.conditions` -- every condition of a device export and
  its device quantities F, S, D, R, C (:func:`condition_muscle_name`);
* :mod:`~bayesmuscle.store.device` -- the conditions and reference/loaded pairs of
  a device export (:func:`store_export`);
* :mod:`~bayesmuscle.store.queries` -- reading back: :func:`load_draws`,
  :func:`load_analysis`, :func:`history`, :func:`check_store`;
* :mod:`~bayesmuscle.store.csv_export` -- :func:`export_csv`, one row per analysis;
* :mod:`~bayesmuscle.store.repeated` -- a site's sessions across subjects: the
  between-session variance and :func:`reliability_sessions`;
* :mod:`~bayesmuscle.store.compare` -- :func:`compare_sessions` (the statistics
  are :func:`bayesmuscle.inference.compare.calibrated_change`);
* :mod:`~bayesmuscle.store.fatigue` -- a history as a probe series and its fatigue
  fit (:func:`history_series`, :func:`fit_history_fatigue`);
* :mod:`~bayesmuscle.store.plot` -- :func:`plot_history`.

Every public name is importable from ``bayesmuscle.store``.
"""

#: Where each public name lives (imported on first use, so that opening a store
#: for ``db init`` does not import the analyses: see :func:`__getattr__`).
_NAMES = {
    "Change": "..inference.compare",
    "calibrated_change": "..inference.compare",
    "change_probability": "..inference.compare",
    "Comparison": ".compare",
    "compare_sessions": ".compare",
    "StoredCondition": ".conditions",
    "condition_muscle_name": ".conditions",
    "_TABLES": ".connection",
    "BUSY_TIMEOUT_S": ".connection",
    "StoreInfo": ".connection",
    "init_store": ".connection",
    "posteriors_dir": ".connection",
    "posterior_file": ".connection",
    "pending_is_stale": ".connection",
    "PENDING_PREFIX": ".connection",
    "STALE_PENDING_S": ".connection",
    "store_info": ".connection",
    "EXPORT_COLUMNS": ".csv_export",
    "STORE_CSV_COLUMNS": ".csv_export",
    "ExportResult": ".csv_export",
    "export_csv": ".csv_export",
    "ExportStoreResult": ".device",
    "StoredPair": ".device",
    "export_muscle_name": ".device",
    "store_export": ".device",
    "HistorySeries": ".fatigue",
    "fit_history_fatigue": ".fatigue",
    "history_series": ".fatigue",
    "parse_session_time": ".names",
    "normalize_name": ".names",
    "normalize_side": ".names",
    "plot_history": ".plot",
    "reliability_sessions": ".repeated",
    "site_between_session": ".repeated",
    "History": ".queries",
    "HistoryRow": ".queries",
    "StoreCheck": ".queries",
    "check_store": ".queries",
    "history": ".queries",
    "load_analysis": ".queries",
    "load_draws": ".queries",
    "_MIGRATIONS": ".schema",
    "_SCHEMA_V1": ".schema",
    "APPLICATION_ID": ".schema",
    "SCHEMA_VERSION": ".schema",
    "SOURCES": ".schema",
    "STATES": ".schema",
    "_tap_set_hash": ".schema",
    "MAX_ADD_ATTEMPTS": ".sessions",
    "MIN_TAPS_PER_STATE": ".sessions",
    "AddResult": ".sessions",
    "TapFile": ".sessions",
    "add_session": ".sessions",
    "read_tap_file": ".sessions",
    "store_analysis": ".sessions",
}
#: The submodules, also importable as attributes (``store.sessions``).
_MODULES = (
    "compare",
    "conditions",
    "connection",
    "csv_export",
    "device",
    "fatigue",
    "names",
    "plot",
    "queries",
    "repeated",
    "schema",
    "sessions",
)


def __getattr__(name: str):
    """A public name (or a submodule) of the store, imported on first use (PEP 562).

    Not cached here, so a name always is the submodule's current one.
    """
    import importlib

    if name in _MODULES:
        return importlib.import_module(f".{name}", __name__)
    if name not in _NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_NAMES[name], __name__), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_NAMES, *_MODULES])


__all__ = [
    "APPLICATION_ID",
    "BUSY_TIMEOUT_S",
    "EXPORT_COLUMNS",
    "MAX_ADD_ATTEMPTS",
    "MIN_TAPS_PER_STATE",
    "PENDING_PREFIX",
    "SCHEMA_VERSION",
    "SOURCES",
    "STALE_PENDING_S",
    "STATES",
    "STORE_CSV_COLUMNS",
    "_MIGRATIONS",
    "_SCHEMA_V1",
    "_TABLES",
    "AddResult",
    "Change",
    "Comparison",
    "ExportResult",
    "ExportStoreResult",
    "History",
    "HistoryRow",
    "HistorySeries",
    "StoreCheck",
    "StoreInfo",
    "StoredCondition",
    "StoredPair",
    "TapFile",
    "_tap_set_hash",
    "add_session",
    "calibrated_change",
    "change_probability",
    "check_store",
    "compare_sessions",
    "condition_muscle_name",
    "export_csv",
    "export_muscle_name",
    "fit_history_fatigue",
    "history",
    "history_series",
    "init_store",
    "load_analysis",
    "load_draws",
    "normalize_name",
    "normalize_side",
    "parse_session_time",
    "pending_is_stale",
    "plot_history",
    "posterior_file",
    "posteriors_dir",
    "read_tap_file",
    "reliability_sessions",
    "store_analysis",
    "store_export",
    "store_info",
]
