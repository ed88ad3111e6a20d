"""Drawing the reproduction's figures in worker processes, beside the simulation.

The figures take longer than the runs (about 1.2 s of matplotlib for the five, plus
0.3 s to import it). :func:`figure_workers` forks the workers before the simulator is
loaded: they import matplotlib and draw a first small figure while the parent imports
numba and runs the batches, then draw one figure each while the parent writes the CSVs.
Forking needs a process with one thread (the workers inherit no locks held by others);
elsewhere, or on one core, the figures are drawn in the calling process.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import threading
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from orthosis.reproduce.figures import FIGURE_FILES, figure_jobs, make_figures, warm_up
from paper.experiments import Run


def _start_worker() -> None:
    warm_up()
    # The drawing allocates many small objects: keep the collector off what the worker
    # inherited and imported (tens of thousands of objects, scanned at every full pass).
    gc.freeze()


def _ready() -> int:
    return os.getpid()


@contextmanager
def figure_workers(max_workers: int | None = None) -> Iterator[ProcessPoolExecutor | None]:
    """Up to ``max_workers`` drawing processes (default: one per core, at most one per figure), or None.

    None when the machine has one core, ``fork`` is not available or the calling process
    runs other threads. The workers are started on entry.
    """
    n = max_workers if max_workers is not None else min(len(FIGURE_FILES), os.cpu_count() or 1)
    if n < 2 or "fork" not in multiprocessing.get_all_start_methods() or threading.active_count() > 1:
        yield None
        return
    pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork"), initializer=_start_worker)
    pool.submit(_ready)  # with fork, the first task starts every worker
    try:
        yield pool
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def draw_figures(
    runs: list[Run], results: dict[str, Any], out_dir: Path, pool: ProcessPoolExecutor | None
) -> list[Future[Path]] | None:
    """Hand the figures to ``pool`` (returns their futures), or draw them here (returns None)."""
    if pool is None:
        make_figures(runs, results, out_dir)
        return None
    return [pool.submit(draw, *args) for _key, draw, args in figure_jobs(runs, results, out_dir)]


def finish_figures(
    pending: list[Future[Path]] | None, runs: list[Run], results: dict[str, Any], out_dir: Path
) -> dict[str, str]:
    """Wait for the figures handed to the workers; key -> file name.

    A drawing error is re-raised; if a worker process died, the figures are drawn here.
    """
    try:
        for future in pending or ():
            future.result()
    except BrokenProcessPool:
        make_figures(runs, results, out_dir)
    return dict(FIGURE_FILES)
