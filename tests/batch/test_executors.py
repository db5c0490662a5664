"""Batch executors: single-threaded local workers, a clear error for a bad scheduler."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bayesmuscle import batch
from bayesmuscle._parallel import local_pool
from bayesmuscle.batch import (
    run_batch,
)
from bayesmuscle.errors import InputError
from tests.batch.helpers import FAST


def test_unreachable_scheduler_is_an_input_error(cohort, tmp_path):
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")
    with (
        dask.config.set({"distributed.comm.timeouts.connect": "1s"}),
        pytest.raises(InputError, match="cannot connect"),
    ):
        run_batch(cohort, tmp_path, scheduler="tcp://127.0.0.1:9", config=FAST)


def _blas_threads() -> tuple[int | None, dict[str, str | None]]:
    """In a worker: OpenBLAS's thread count (as loaded) and the BLAS variables."""
    import ctypes

    import numpy  # noqa: F401  (loads OpenBLAS)

    with open("/proc/self/maps") as fh:
        libs = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ".so" in ln})
    counts = []
    for lib in libs:
        handle = ctypes.CDLL(lib)
        for name in (
            "scipy_openblas_get_num_threads64_",
            "openblas_get_num_threads64_",
            "openblas_get_num_threads",
        ):
            if hasattr(handle, name):
                counts.append(int(getattr(handle, name)()))
                break
    env = {v: os.environ.get(v) for v in batch.BLAS_THREAD_VARIABLES}
    return (max(counts) if counts else None), env


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_workers_are_single_threaded(method):
    before = {v: os.environ.get(v) for v in batch.BLAS_THREAD_VARIABLES}
    with local_pool(1, method, batch._init_worker) as pool:
        threads, env = pool.submit(_blas_threads).result()
    assert env == dict.fromkeys(batch.BLAS_THREAD_VARIABLES, "1")
    if threads is None:
        pytest.skip("NumPy is not linked with a recognisable OpenBLAS")
    assert threads == 1
    assert {v: os.environ.get(v) for v in batch.BLAS_THREAD_VARIABLES} == before
