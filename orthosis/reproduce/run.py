"""Entry point of the reproduction: run everything and write the files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from control_core.contract import finite_or_none
from orthosis.reproduce.drawing import draw_figures, figure_workers, finish_figures
from orthosis.reproduce.report import render_report
from paper.claims import evaluate_claims
from paper.experiments import ProgressCallback, ReproductionConfig, run_all, write_csv
from paper.summary import summarise

REPORT_FILE = "report.md"
RESULTS_FILE = "results.json"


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
    with figure_workers() as pool:
        runs = run_all(cfg, progress, extra_steps=extra)
        total = len(runs) + extra
        results = summarise(cfg, runs)
        pending = draw_figures(runs, results, out, pool)
        csv_files = []
        for run in runs:
            csv_files.append(f"{run.spec.stem}.csv")
            write_csv(out / csv_files[-1], run.result)
        if progress is not None:
            progress(len(runs) + 1, total, "csv files")
        figures = finish_figures(pending, runs, results, out)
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
