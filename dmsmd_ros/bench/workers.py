"""Worker processes for benchmarks that run cells in parallel (``--jobs``).

Each worker is a fresh interpreter (``spawn``) whose BLAS runs on one thread.  ``--jobs N`` puts
N processes on N cores; OpenBLAS's default threads on top of them oversubscribe the cores, and its
threads then wait on each other: a batched ``numpy.linalg.solve`` of 50 beliefs of dimension 100
(full-state DSMD on 50 agents) took 1.16 s with 2 threads and another process busy, 5.8 ms with
one thread (measured on the 2-core benchmark machine).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

#: the thread counts of the BLAS libraries numpy and scipy may load
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def process_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """``workers`` spawned processes, each with single-threaded BLAS.  The parent's environment
    says so while the pool lives (a worker is started when work is submitted, and reads it when it
    first imports numpy); it is restored afterwards."""
    saved = {k: os.environ.get(k) for k in BLAS_THREADS}
    os.environ.update({k: "1" for k in BLAS_THREADS})
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            yield pool
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
