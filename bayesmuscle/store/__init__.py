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

from ..inference.compare import Change, calibrated_change, change_probability
from .compare import Comparison, compare_sessions
from .conditions import StoredCondition, condition_muscle_name
from .connection import (
    _TABLES,
    BUSY_TIMEOUT_S,
    StoreInfo,
    init_store,
    posteriors_dir,
    store_info,
)
from .csv_export import EXPORT_COLUMNS, ExportResult, export_csv
from .device import ExportStoreResult, StoredPair, export_muscle_name, store_export
from .fatigue import HistorySeries, fit_history_fatigue, history_series
from .names import parse_session_time
from .plot import plot_history
from .queries import (
    History,
    HistoryRow,
    StoreCheck,
    check_store,
    history,
    load_analysis,
    load_draws,
)
from .repeated import reliability_sessions
from .schema import (
    _MIGRATIONS,
    _SCHEMA_V1,
    APPLICATION_ID,
    SCHEMA_VERSION,
    SOURCES,
    STATES,
    _tap_set_hash,
)
from .sessions import (
    MAX_ADD_ATTEMPTS,
    MIN_TAPS_PER_STATE,
    AddResult,
    TapFile,
    add_session,
    read_tap_file,
    store_analysis,
)

__all__ = [
    "APPLICATION_ID",
    "BUSY_TIMEOUT_S",
    "EXPORT_COLUMNS",
    "MAX_ADD_ATTEMPTS",
    "MIN_TAPS_PER_STATE",
    "SCHEMA_VERSION",
    "SOURCES",
    "STATES",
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
    "parse_session_time",
    "plot_history",
    "posteriors_dir",
    "read_tap_file",
    "reliability_sessions",
    "store_analysis",
    "store_export",
    "store_info",
]
