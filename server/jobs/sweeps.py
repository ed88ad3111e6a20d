"""Population sweeps asked through the API, each run by a worker process of its own.

A sweep never runs in the server's process nor in the control loop's:
:class:`SweepService` writes the checked configuration to a folder of its own
(``<database>-sweeps/<id>/sweep.toml``) and starts ``python -m sweeps.worker``
on it, which lowers its own priority (``SCHED_IDLE``, nice 19) and simulates with
fewer threads than the machine has cores (one on two cores). One sweep runs at a time;
sessions start and run while it does. Progress and the outcome are read back from the
folder's ``status.json``; cancelling sends the worker SIGTERM (it stops after the chunk
in progress), then SIGKILL if it has not stopped within a few seconds.

The sweep's parts need the ``sweep`` extra (numba, scipy, pyarrow; SALib for Sobol
indices); without it the service says which modules are missing and the routes answer
503.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.errors import ConflictError, UnavailableError
from sessions.errors import NotFoundError
from sweeps.worker import CONFIG_FILE, DATASET_FILE, VALUES_FILE, read_status, write_status

REQUIRED_MODULES: tuple[str, ...] = ("numba", "scipy", "pyarrow")
"""What a worker imports to run any sweep (the ``sweep`` extra)."""
SENSITIVITY_MODULES: tuple[str, ...] = ("SALib",)
"""What a sweep with Sobol indices imports as well."""
EXTRA_HINT = "install the 'sweep' extra: pip install 'knee-orthosis[sweep]'"

CANCEL_GRACE_S = 5.0
"""How long a cancelled worker may take to finish its chunk before it is killed."""
ACTIVE_STATES = ("starting", "running", "cancelling")
DOWNLOADABLE = re.compile(r"^[A-Za-z0-9_.-]+\.(png|md|parquet|toml|json)$")
"""Files of a sweep's folder that can be downloaded (no sub-folders, no status or log)."""
_HIDDEN = {"status.json", "manifest.json", "request.json", VALUES_FILE}


def sweeps_root(db_path: Path) -> Path:
    """Where a server keeps its sweeps: ``<database stem>-sweeps/`` beside the database."""
    return db_path.with_name(f"{db_path.stem}-sweeps")


def missing_modules(sensitivity: bool = False) -> list[str]:
    """The modules a sweep needs that cannot be imported here (found without importing them)."""
    names = REQUIRED_MODULES + (SENSITIVITY_MODULES if sensitivity else ())
    missing = []
    for name in names:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            missing.append(name)
    return missing


def require_extra(sensitivity: bool = False) -> None:
    """Raise 503 naming the extra when a module a sweep needs is missing."""
    missing = missing_modules(sensitivity)
    if missing:
        raise UnavailableError(f"sweeps need {', '.join(missing)}, which this server lacks; {EXTRA_HINT}")


@dataclass
class _Worker:
    """A worker this server started."""

    sweep_id: int
    process: subprocess.Popen[bytes]
    cancel_requested: bool = False


class SweepService:
    """The sweeps of one server: start (one at a time), progress, results, cancel.

    Args:
        root: Folder of the sweeps (one sub-folder per sweep, named by its id).
        threads: Simulation threads of a worker; default one fewer than the cores (at least 1).

    Thread-safe: the routes call it from FastAPI's worker threads.
    """

    def __init__(self, root: Path, *, threads: int | None = None) -> None:
        self.root = root
        self.threads = threads if threads is not None else max(1, (os.cpu_count() or 1) - 1)
        self._lock = threading.Lock()
        self._worker: _Worker | None = None

    def folder(self, sweep_id: int) -> Path:
        """The folder of sweep ``sweep_id`` (404 when there is no such sweep)."""
        path = self.root / str(sweep_id)
        if not (path / CONFIG_FILE).is_file():
            raise NotFoundError("sweep", sweep_id)
        return path

    def _ids(self) -> list[int]:
        if not self.root.is_dir():
            return []
        return sorted(int(p.name) for p in self.root.iterdir() if p.name.isdigit() and (p / CONFIG_FILE).is_file())

    def _running(self) -> _Worker | None:
        worker = self._worker
        if worker is None:
            return None
        if worker.process.poll() is None:
            status = read_status(self.root / str(worker.sweep_id)) or {}
            if status.get("state") in ACTIVE_STATES or status.get("state") is None:
                return worker
            # It has written its outcome and is exiting: wait for that.
            with contextlib.suppress(subprocess.TimeoutExpired):
                worker.process.wait(CANCEL_GRACE_S)
            if worker.process.poll() is None:
                return worker
        self._finish(worker)
        self._worker = None
        return None

    def _finish(self, worker: _Worker) -> None:
        """Record how a worker ended when it could not say so itself (killed, crashed)."""
        folder = self.root / str(worker.sweep_id)
        status = read_status(folder) or {}
        if status.get("state") in (None, *ACTIVE_STATES):
            code = worker.process.returncode
            state = "cancelled" if worker.cancel_requested else "failed"
            error = None if worker.cancel_requested else f"the worker process ended with status {code}"
            write_status(folder, {**status, "state": state, "error": error, "ended_at": time.time()})

    def start(self, config_text: str, info: dict[str, Any]) -> dict[str, Any]:
        """Start a worker on a checked configuration; its status (state ``starting``).

        Args:
            config_text: The sweep's TOML, already checked (:mod:`server.jobs.sweep_request`).
            info: What the listing shows of it (cases, populations, laws, tests).

        Raises:
            ConflictError: A sweep is running.
        """
        with self._lock:
            running = self._running()
            if running is not None:
                raise ConflictError(
                    f"sweep {running.sweep_id} is running; one sweep runs at a time (cancel it or wait for it)"
                )
            ids = self._ids()
            sweep_id = (ids[-1] + 1) if ids else 1
            folder = self.root / str(sweep_id)
            folder.mkdir(parents=True, exist_ok=False)
            (folder / "request.json").write_text(json.dumps(info), encoding="utf-8")
            write_status(folder, {"state": "starting", "pid": None, "done": 0, "total": info.get("chunks"),
                                  "label": "starting", "started_at": time.time(), "error": None})  # fmt: skip
            (folder / CONFIG_FILE).write_text(config_text, encoding="utf-8")
            env = {**os.environ, "NUMBA_NUM_THREADS": str(self.threads), "OMP_NUM_THREADS": "1"}
            try:
                with (folder / "worker.log").open("wb") as log:
                    process = subprocess.Popen(
                        [sys.executable, "-m", "sweeps.worker", str(folder)],
                        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                        start_new_session=True,  # a Ctrl+C meant for the server reaches it through the server
                    )  # fmt: skip
            except OSError as exc:
                shutil.rmtree(folder, ignore_errors=True)  # a sweep that never started leaves nothing behind
                raise UnavailableError(f"could not start the sweep's worker process: {exc}") from None
            self._worker = _Worker(sweep_id, process)
            return self._describe(sweep_id)

    def _describe(self, sweep_id: int) -> dict[str, Any]:
        folder = self.root / str(sweep_id)
        status = read_status(folder) or {"state": "failed", "error": "no status"}
        worker = self._worker
        ours = worker is not None and worker.sweep_id == sweep_id
        if status.get("state") in ACTIVE_STATES and not ours:
            status = {**status, "state": "interrupted", "error": "the server stopped while it ran"}
        if ours and worker is not None and worker.cancel_requested and status.get("state") in ACTIVE_STATES:
            status = {**status, "state": "cancelling"}
        try:
            request = json.loads((folder / "request.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            request = {}
        keep = ("state", "pid", "done", "total", "label", "started_at", "ended_at", "error", "priority", "rows")
        out = {"id": sweep_id, **{k: status.get(k) for k in keep}, "request": request}
        out["worker_pid"] = worker.process.pid if ours and worker is not None else None
        return out

    def status(self, sweep_id: int) -> dict[str, Any]:
        """State and progress of a sweep (404 when unknown)."""
        self.folder(sweep_id)
        with self._lock:
            self._running()
            return self._describe(sweep_id)

    def list(self) -> list[dict[str, Any]]:
        """Every sweep of this server's folder, newest first."""
        with self._lock:
            self._running()
            return [self._describe(i) for i in reversed(self._ids())]

    def cancel(self, sweep_id: int) -> dict[str, Any]:
        """Ask a running sweep to stop (409 when it is not running)."""
        self.folder(sweep_id)
        with self._lock:
            worker = self._running()
            if worker is None or worker.sweep_id != sweep_id:
                raise ConflictError(f"sweep {sweep_id} is not running")
            worker.cancel_requested = True
            worker.process.terminate()
            name = f"sweep-{sweep_id}-cancel"
            threading.Thread(target=self._kill_later, args=(worker,), name=name, daemon=True).start()
            return self._describe(sweep_id)

    def _kill_later(self, worker: _Worker) -> None:
        try:
            worker.process.wait(CANCEL_GRACE_S)
        except subprocess.TimeoutExpired:
            worker.process.kill()
            worker.process.wait()
        with self._lock:
            self._running()

    def results(self, sweep_id: int) -> dict[str, Any]:
        """A finished sweep's summary, histogram values and downloadable files (409 before it is done)."""
        folder = self.folder(sweep_id)
        status = self.status(sweep_id)
        if status["state"] != "done":
            raise ConflictError(f"sweep {sweep_id} is {status['state']}; its results come when it is done")
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        values = json.loads((folder / VALUES_FILE).read_text(encoding="utf-8"))
        files = sorted(p.name for p in folder.iterdir() if DOWNLOADABLE.match(p.name) and p.name not in _HIDDEN)
        return {"id": sweep_id, "summary": summary, "values": values, "files": files, "dataset": DATASET_FILE}

    def file(self, sweep_id: int, name: str) -> Path:
        """A downloadable file of a sweep (404 for anything else)."""
        folder = self.folder(sweep_id)
        path = folder / name
        if not DOWNLOADABLE.match(name) or name in _HIDDEN or not path.is_file():
            raise NotFoundError(f"file of sweep {sweep_id}", name)
        return path

    def delete(self, sweep_id: int) -> None:
        """Remove a sweep's folder (409 while it runs)."""
        folder = self.folder(sweep_id)
        with self._lock:
            worker = self._running()
            if worker is not None and worker.sweep_id == sweep_id:
                raise ConflictError(f"sweep {sweep_id} is running; cancel it first")
            shutil.rmtree(folder)

    def shutdown(self, timeout_s: float = CANCEL_GRACE_S) -> None:
        """Stop a running worker (SIGTERM, then SIGKILL) before the server exits."""
        with self._lock:
            worker = self._running()
            if worker is None:
                return
            worker.cancel_requested = True
            worker.process.terminate()
        try:
            worker.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            worker.process.kill()
            worker.process.wait()
        with self._lock:
            self._running()
