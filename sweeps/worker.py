"""A sweep in a worker process of its own: ``python -m sweeps.worker DIR``.

The server starts one for each sweep asked through its API (:mod:`server.jobs.sweeps`), so
that the simulation never runs in the server's process nor in the control loop's. The
worker first lowers its own priority (``SCHED_IDLE`` where Linux offers it, and nice
19), reads ``DIR/sweep.toml``, runs :func:`~sweeps.runner.run_sweep` into
``DIR`` and keeps ``DIR/status.json`` up to date (written whole and renamed, so a reader
never sees half of it):

``{"state": "running" | "done" | "cancelled" | "failed", "pid", "done", "total",
"label", "started_at", "updated_at", "ended_at", "error", "priority"}``

When done it also writes ``cases.parquet`` (the whole dataset in one file) and
``values.json`` (the per-case values the population view draws as histograms). SIGTERM
(the API's cancel) stops it after the chunk in progress, keeping the finished ones; it
also stops by itself when the process that started it is gone.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

STATUS_FILE = "status.json"
VALUES_FILE = "values.json"
DATASET_FILE = "cases.parquet"
CONFIG_FILE = "sweep.toml"

HISTOGRAM_METRICS: dict[str, tuple[str, str]] = {
    "tracking.rmse_rad": ("tracking", "tracking RMSE (rad)"),
    "tracking.max_abs_torque_nm": ("tracking", "largest tracking torque (N m)"),
    "safety.overshoot_rad": ("safety", "safety-step overshoot (rad)"),
    "safety.peak_speed_towards_target_rad_s": ("safety", "safety-step peak speed (rad/s)"),
    "disturbance.max_abs_deviation_in_window_rad": ("disturbance", "deviation caused by the wearer's push (rad)"),
}
"""Columns kept per case in ``values.json``: metric -> (test it needs, label)."""


def write_status(folder: Path, status: dict[str, Any]) -> None:
    """Write ``status.json`` atomically (a temporary file renamed)."""
    tmp = folder / (STATUS_FILE + ".tmp")
    tmp.write_text(json.dumps({**status, "updated_at": time.time()}), encoding="utf-8")
    os.replace(tmp, folder / STATUS_FILE)


def read_status(folder: Path) -> dict[str, Any] | None:
    """The last status written, or None when there is none (or it cannot be read)."""
    try:
        status: dict[str, Any] = json.loads((folder / STATUS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return status


def lower_priority() -> dict[str, Any]:
    """Give this process the lowest CPU priority the OS offers; says what was granted."""
    granted: dict[str, Any] = {"sched_idle": False, "nice": None}
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_IDLE"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            granted["sched_idle"] = True
    with contextlib.suppress(OSError):
        granted["nice"] = os.nice(19 - os.nice(0))
    return granted


def _finite_list(values: Any) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in values.tolist()]


def histogram_values(config: Any, table: Any) -> dict[str, Any]:
    """Per metric, population and law: every case's value (None where not finite)."""
    from sweeps.frame import frame

    f = frame(config, table)
    metrics = {}
    for column, (test, label) in HISTOGRAM_METRICS.items():
        if test not in config.tests:
            continue
        values = {p.name: {k: _finite_list(f[(p.name, k)][column]) for k in config.laws} for p in config.populations}
        metrics[column] = {"label": label, "values": values}
    return {"populations": [p.name for p in config.populations], "laws": list(config.laws), "metrics": metrics}


def _stop_on_sigterm(_signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGTERM)
            return


def run(folder: Path) -> int:
    """Run the sweep of ``folder``; the exit status (0 done, 1 failed, 130 cancelled)."""
    total = (read_status(folder) or {}).get("total")  # the server's estimate, until the configuration is read
    status: dict[str, Any] = {"state": "running", "pid": os.getpid(), "done": 0, "total": total, "label": "start"}
    status.update(started_at=time.time(), ended_at=None, error=None, priority=lower_priority())
    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    write_status(folder, status)

    def progress(done: int, total: int, label: str) -> None:
        status.update(done=done, total=total, label=label)
        write_status(folder, status)

    code = 0
    try:
        import pyarrow.parquet as pq

        from sweeps.config import parse_config
        from sweeps.runner import run_sweep

        config = parse_config((folder / CONFIG_FILE).read_text(encoding="utf-8"))
        status["total"] = config.n_chunks
        result = run_sweep(config, folder, progress=progress)
        status["label"] = "writing the dataset"
        write_status(folder, status)
        pq.write_table(result.table, folder / DATASET_FILE)
        values = histogram_values(config, result.table)
        (folder / VALUES_FILE).write_text(json.dumps(values), encoding="utf-8")
        status.update(state="done", label="done", rows=result.table.num_rows, figures=result.figures)
    except KeyboardInterrupt:
        status.update(state="cancelled", label="cancelled")
        code = 130
    except Exception as exc:  # the server shows the reason; the traceback goes to worker.log
        import traceback

        traceback.print_exc()
        status.update(state="failed", error=f"{type(exc).__name__}: {exc}")
        code = 1
    status["ended_at"] = time.time()
    write_status(folder, status)
    return code


def main(argv: list[str] | None = None) -> int:
    """``python -m sweeps.worker DIR``."""
    parser = argparse.ArgumentParser(prog="python -m sweeps.worker", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="the sweep's folder (holds sweep.toml)")
    args = parser.parse_args(argv)
    return run(args.folder)


if __name__ == "__main__":
    sys.exit(main())
