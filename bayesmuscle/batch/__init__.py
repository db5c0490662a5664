"""Cohort runs: every muscle state of a manifest, on local processes or a Dask cluster.

A study lists its taps in a manifest, ``MANIFEST.csv``, one tap file per row; the
rows of one ``(subject, muscle, side, session)`` form one analysis, the
muscle-state posterior of its relaxed with its tensed taps
(:func:`~bayesmuscle.inference.state.analyze_state`). :func:`run_batch` runs them
all, resumably, and writes one results table. One module per job (imports point
down the list):

* :mod:`~bayesmuscle.batch.manifest` -- the manifest format, :func:`read_batch_manifest`;
* :mod:`~bayesmuscle.batch.tasks` -- :class:`AnalysisTask`, :func:`plan_batch`,
  the per-analysis seeds (:func:`analysis_seed`);
* :mod:`~bayesmuscle.batch.worker` -- one analysis in a worker,
  :func:`run_analysis`, and its JSON record (:func:`read_record`);
* :mod:`~bayesmuscle.batch.results` -- the results table (:func:`results_table`,
  :func:`write_results`, :data:`RESULT_COLUMNS`);
* :mod:`~bayesmuscle.batch.store_adapter` -- adding analyses to a store and taking
  them from it;
* :mod:`~bayesmuscle.batch.executors` -- local process pool or dask.distributed;
* :mod:`~bayesmuscle.batch.run` -- the driver, :func:`run_batch`.

Every public name is importable from ``bayesmuscle.batch``.
"""

from .._parallel import BLAS_THREAD_VARIABLES
from .executors import _init_worker
from .manifest import (
    BATCH_MANIFEST_COLUMNS,
    MANIFEST_COLUMNS,
    STATES,
    ManifestRow,
    read_batch_manifest,
    read_manifest,
)
from .results import RESULT_COLUMNS, results_table, write_results
from .run import BatchSummary, run_batch
from .tasks import AnalysisTask, analysis_seed, plan_batch
from .worker import RECORD_SCHEMA, _reusable, read_record, run_analysis

__all__ = [
    "BATCH_MANIFEST_COLUMNS",
    "BLAS_THREAD_VARIABLES",
    "MANIFEST_COLUMNS",
    "RECORD_SCHEMA",
    "RESULT_COLUMNS",
    "STATES",
    "AnalysisTask",
    "BatchSummary",
    "ManifestRow",
    "_init_worker",
    "_reusable",
    "analysis_seed",
    "plan_batch",
    "read_batch_manifest",
    "read_manifest",
    "read_record",
    "results_table",
    "run_analysis",
    "run_batch",
    "write_results",
]
