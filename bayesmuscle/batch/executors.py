"""Where the analyses of a batch run: a local process pool or a Dask cluster.

Why a module of its own: the executors differ only in how they submit
:func:`~bayesmuscle.batch.worker.run_analysis` and collect its records
(:class:`_Executor`); everything else in a batch is the same for both.

One function, two executors
    The work of an analysis is :func:`run_analysis`, a top-level function of one
    picklable :class:`AnalysisTask` (file paths, model, seed, sampler settings,
    output folder). It reads the taps, runs the analysis, writes the netCDF
    posterior and a small JSON record, and returns the record (a plain dict); it
    never raises for a bad analysis (the error is in the record). :func:`run_batch`
    hands the tasks to a local :class:`concurrent.futures.ProcessPoolExecutor`
    (default) or to a ``dask.distributed`` cluster (``scheduler=``); nothing else
    changes. Workers run one analysis at a time, single-threaded for BLAS:
    ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` are set to
    1 in the environment the local workers are started with (so the 'spawn' and
    'forkserver' start methods import NumPy with them), and again by the worker
    initializer (with ``threadpoolctl``, if installed, also limiting libraries
    already loaded, as after 'fork'). Dask's nanny sets the same variables
    (``distributed.nanny.pre-spawn-environ``). With Dask, the tap files and the
    results folder must be reachable by the workers under the same paths (a
    shared file system).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NamedTuple

from .._parallel import cores, limit_threads, local_pool
from ..errors import InputError
from ..inference import state as _state
from .tasks import AnalysisTask
from .worker import run_analysis

__all__: list[str] = []


#: How often a local worker checks that the batch driver still runs [s].
PARENT_POLL_S = 1.0


def exit_with_parent(poll_s: float = PARENT_POLL_S) -> None:
    """Make this worker process exit when the process that started it dies.

    A daemon thread compares :func:`os.getppid` with the parent at start every
    ``poll_s`` seconds; when the driver is killed (even with SIGKILL, which it
    cannot catch) the worker is re-parented and exits at once with status 1,
    abandoning its analysis (whose files are written atomically, so nothing
    half-written is left but a temporary file the next run removes).
    """
    import os
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="bayesmuscle-parent-watch", daemon=True).start()


def _init_worker() -> None:
    """Initializer of local workers: exit with the driver, single-threaded BLAS/OpenMP.

    :func:`exit_with_parent`, :func:`bayesmuscle._parallel.limit_threads`, then emcee
    and ArviZ are imported, so that the first analysis' ``elapsed_s`` is not
    inflated by them.
    """
    exit_with_parent()
    limit_threads()
    import emcee  # noqa: F401

    _state.arviz()


class _Executor(NamedTuple):
    submit: Callable[[AnalysisTask], Any]
    as_completed: Callable[[Sequence[Any]], Iterator[Any]]
    description: str


@contextlib.contextmanager
def _executor(workers: int | None, scheduler: Any, start_method: str, n_tasks: int):
    """The executor of a batch: a local process pool or a dask.distributed client."""
    if scheduler is None:
        from concurrent.futures import as_completed

        n = max(1, min(workers or cores(), cores(), n_tasks))  # more would only compete
        with local_pool(n, start_method, _init_worker) as pool:
            yield _Executor(
                lambda t: pool.submit(run_analysis, t),
                as_completed,
                f"{n} local worker process{'es' if n > 1 else ''}",
            )
        return
    try:
        import distributed
    except ImportError:
        raise InputError(
            "--scheduler",
            "needs dask.distributed, which is not installed",
            "install it (pip install 'bayesmuscle[dask]') or run without --scheduler",
        ) from None
    own = isinstance(scheduler, str)
    if own:
        try:
            client = distributed.Client(scheduler)  # timeout: distributed.comm.timeouts.connect
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(
                "--scheduler",
                f"cannot connect to {scheduler} ({exc})",
                "check the address (tcp://HOST:PORT) and that the scheduler runs",
            ) from None
    else:
        client = scheduler
    submitted: list[Any] = []

    def submit(task: AnalysisTask):
        submitted.append(client.submit(run_analysis, task, pure=False))
        return submitted[-1]

    address = getattr(getattr(client, "scheduler", None), "address", scheduler)
    try:
        yield _Executor(submit, distributed.as_completed, f"dask scheduler {address}")
    except BaseException:
        client.cancel(submitted)
        raise
    finally:
        if own:
            client.close()


def _progress_bar(show: bool, total: int, skipped: int):
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        desc=f"batch ({skipped} skipped)",
        unit="analysis",
        disable=not show,
        file=sys.stderr,
        dynamic_ncols=True,
    )
