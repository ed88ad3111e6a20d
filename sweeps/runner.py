"""Running a sweep: chunks in this process or on a Dask cluster, then the report.

:func:`run_sweep` is the programmatic entry point (the CLI and, later, a server route
call it). Finished chunks are written as they complete; an interrupted sweep keeps them
and ``resume=True`` runs only the missing ones. The report is built from the whole
dataset once every chunk is there.
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from sweeps import store
from sweeps.budget import check_memory
from sweeps.chunk import run_chunk
from sweeps.config import SweepConfig

Progress = Callable[[int, int, str], None]
"""``progress(done, total, label)`` after each chunk."""

SUMMARY_FILE = "summary.json"
REPORT_FILE = "report.md"


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes:
        out_dir: Its folder.
        table: Every row (one per case, population and law).
        summary: The report's numbers (also in ``summary.json``).
        report_path: The Markdown report.
        figures: File names of the figures.
        chunks_run: Chunks computed by this call (the others were already there).
    """

    out_dir: Path
    table: pa.Table
    summary: dict[str, Any]
    report_path: Path
    figures: list[str]
    chunks_run: int


@contextlib.contextmanager
def _interrupt_between_chunks() -> Iterator[threading.Event]:
    """Ctrl+C while chunks run in this process: an event the chunk loop acts on.

    Python's own SIGINT handler raises KeyboardInterrupt wherever the main thread is, and
    a library running at that moment may take it for its own (the sweep then ended 0,
    its Ctrl+C lost). This handler only notes the press; the loop stops after the chunk
    it is in, whose rows are then on disk. A second press raises at once. Only in the
    main thread with Python's default handler in place; elsewhere nothing changes.
    """
    pressed = threading.Event()
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield pressed
        return

    def note(_signum: int, _frame: object) -> None:
        if pressed.is_set():
            raise KeyboardInterrupt
        pressed.set()

    signal.signal(signal.SIGINT, note)
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _run_local(
    config: SweepConfig, out: Path, todo: list[int], done: int, progress: Progress | None, backend: str
) -> None:
    with _interrupt_between_chunks() as interrupted:
        for chunk in todo:
            store.write_chunk(out, chunk, run_chunk(config, chunk, backend=backend))
            done += 1
            if progress is not None:
                progress(done, config.n_chunks, f"chunk {chunk}")
            if interrupted.is_set():
                raise KeyboardInterrupt


def _run_dask(
    config: SweepConfig, out: Path, todo: list[int], done: int, progress: Progress | None, backend: str, client: Any
) -> None:
    from distributed import as_completed

    futures = [
        client.submit(run_chunk, config, chunk, backend=backend, threads=1, key=f"sweep-{config.digest()}-{chunk}")
        for chunk in todo
    ]
    index = {f.key: chunk for f, chunk in zip(futures, todo, strict=True)}
    try:
        for future in as_completed(futures):  # type: ignore[no-untyped-call]
            store.write_chunk(out, index[future.key], future.result())
            done += 1
            if progress is not None:
                progress(done, config.n_chunks, f"chunk {index[future.key]}")
    finally:
        client.cancel(futures)


def run_sweep(
    config: SweepConfig,
    out_dir: str | Path,
    *,
    client: Any = None,
    progress: Progress | None = None,
    resume: bool = False,
    backend: str = "auto",
) -> SweepResult:
    """Run (or finish) a sweep and write its dataset, figures and report to ``out_dir``.

    Args:
        config: The validated sweep.
        out_dir: Output folder (created if needed).
        client: A ``dask.distributed.Client``; None runs the chunks in this process.
        progress: Called after each chunk.
        resume: Continue a sweep started in ``out_dir``, skipping finished chunks.
        backend: Batch simulator back end (``auto``, ``numba``, ``numpy``).

    Raises:
        ParameterError: Before anything runs, when the sweep would not fit in memory or
            ``out_dir`` holds another sweep.
        KeyboardInterrupt: Finished chunks stay on disk for ``resume``.
    """
    from sweeps.analysis import summarise
    from sweeps.figures import make_figures
    from sweeps.report import render_report

    check_memory(config)
    out = Path(out_dir)
    done = store.prepare(out, config, resume=resume)
    todo = [c for c in range(config.n_chunks) if c not in done]
    if progress is not None:
        progress(len(done), config.n_chunks, "resumed" if done else "start")
    if client is None:
        _run_local(config, out, todo, len(done), progress, backend)
    else:
        _run_dask(config, out, todo, len(done), progress, backend, client)
    table = store.read_dataset(out)
    summary = summarise(config, table)
    figures = make_figures(config, table, summary, out)
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2, default=float), encoding="utf-8")
    report = out / REPORT_FILE
    report.write_text(render_report(config, summary, figures), encoding="utf-8")
    return SweepResult(out, table, summary, report, figures, len(todo))
