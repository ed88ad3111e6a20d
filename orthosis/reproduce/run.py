"""Entry point of the reproduction: run everything and write the files."""

from __future__ import annotations

import json
import multiprocessing
import threading
from pathlib import Path
from typing import Any

from control_core.contract import finite_or_none
from orthosis.reproduce.claims import evaluate_claims
from orthosis.reproduce.experiments import (
    ProgressCallback,
    ReproductionConfig,
    Run,
    run_all,
    summarise,
    write_csv,
)
from orthosis.reproduce.figures import make_figures
from orthosis.reproduce.report import render_report

REPORT_FILE = "report.md"
RESULTS_FILE = "results.json"


def _write_csvs(out: Path, runs: list[Run]) -> None:
    for run in runs:
        write_csv(out / f"{run.spec.stem}.csv", run.result)


def _start_csv_writer(out: Path, runs: list[Run]) -> multiprocessing.process.BaseProcess | None:
    """A forked process writing the CSVs, or None (then they are written at the join)."""
    if "fork" not in multiprocessing.get_all_start_methods() or threading.active_count() > 1:
        return None
    child = multiprocessing.get_context("fork").Process(target=_write_csvs, args=(out, runs), daemon=True)
    child.start()
    return child


def _finish_csv_writer(child: multiprocessing.process.BaseProcess | None, out: Path, runs: list[Run]) -> None:
    if child is not None:
        child.join()
        if child.exitcode == 0:
            return
    _write_csvs(out, runs)


def run_reproduction(
    out_dir: str | Path,
    progress: ProgressCallback | None = None,
    *,
    config: ReproductionConfig | None = None,
) -> dict[str, Any]:
    """Run the paper's experiments in simulation and write the results to ``out_dir``.

    Writes ``results.json``, one CSV per run (``<experiment>_<subject>_<controller>.csv``),
    the figures (``fig4``-``fig8`` PNGs) and ``report.md``.

    Args:
        out_dir: Output directory (created if needed).
        progress: Called as ``progress(done, total, label)`` after each run and after
            each of the writing steps.
        config: Durations and criteria; the defaults reproduce the paper's tests.

    Returns:
        The results dictionary also written to ``results.json``.
    """
    cfg = config or ReproductionConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    extra = 3
    runs = run_all(cfg, progress, extra_steps=extra)
    total = len(runs) + extra
    results = summarise(cfg, runs)
    csv_files = [f"{run.spec.stem}.csv" for run in runs]
    # Formatting the CSVs and drawing the figures each take about as long as the runs
    # themselves; in a single-threaded process a forked child writes the CSVs meanwhile.
    writer = _start_csv_writer(out, runs)
    figures = make_figures(runs, results, out)
    _finish_csv_writer(writer, out, runs)
    if progress is not None:
        progress(len(runs) + 1, total, "csv files")
    if progress is not None:
        progress(len(runs) + 2, total, "figures")
    claims = evaluate_claims(results)
    results["claims"] = [c.to_dict() for c in claims]
    results["files"] = {"results": RESULTS_FILE, "report": REPORT_FILE, "csv": csv_files, "figures": figures}
    (out / REPORT_FILE).write_text(render_report(results, claims), encoding="utf-8")
    safe: dict[str, Any] = finite_or_none(results)
    (out / RESULTS_FILE).write_text(json.dumps(safe, indent=2, allow_nan=False), encoding="utf-8")
    if progress is not None:
        progress(total, total, "report")
    return safe
