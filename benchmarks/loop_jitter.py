"""Timing of the real 1 kHz control loop, alone and under the server's kind of load.

Cases, each run for ``--seconds``:

- ``bare``: a reference loop with the same pacer (sleep, then spin to an absolute
  deadline), the same thread priority and switch interval, and no work;
- ``sim`` / ``can-emulated``: the real :class:`SessionRunner` tracking a sine on that
  backend;
- ``sim+load`` / ``can-emulated+load``: the same with, in the same process, threads
  doing what the server and the recorder do: JSON-encoding status snapshots (500 per
  second, the API load target), telemetry messages (10 clients at 50 Hz), and SQLite
  writes of packed sample chunks (4 transactions per second) drained from the loop's
  queue.

- ``process:sim+load`` / ``process:can-emulated+load``: the loop in a child process of
  its own (:class:`ProcessSessionRunner`, as the server runs it) with the same load
  threads in this process;
- ``bare+load``: the reference loop with the same load threads, which separates what
  the load does to any loop in this process from what the control work adds.

Prints rate, lateness p50 / p99 / max and missed ticks for each case, the ratio of each
p99 to the bare p99 and to the loaded bare p99, and, as the last line, one JSON object
with all figures. Lateness is measured after the final spin, so an unloaded loop sits
near the clock-read floor (well under a microsecond): a ratio to that floor says little,
which is why the loaded reference is printed too.
Targets on a 2-core machine: no missed ticks, p99 lateness under 200 us, loaded p99
within 2x of the bare loop's.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import queue
import sqlite3
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from control_core.actuators.registry import create_actuator
from control_core.controllers import controller_preset
from control_core.realtime import request_realtime_priority
from control_core.runtime.process_runner import ProcessSessionRunner
from control_core.runtime.runner import RunConfig, SessionRunner
from control_core.runtime.timing import DeadlinePacer, set_switch_interval
from control_core.subject import subject_preset
from control_core.trajectories import Sine


def bare_loop(seconds: float, load: Load | None = None) -> dict[str, Any]:
    """The pacer in a thread with the control loop's settings and no work."""
    pacer = DeadlinePacer(0.001)
    result: dict[str, Any] = {}

    def run() -> None:
        set_switch_interval()
        pacer.realtime_priority = request_realtime_priority()
        pacer.start()
        n = int(seconds * 1000)
        for _ in range(n):
            pacer.wait()
        result.update(pacer.stats().as_dict())

    th = threading.Thread(target=run, name="bare-loop")
    th.start()
    if load is not None:
        load.start()
    th.join()
    if load is not None:
        load.join()
    return result


class Load:
    """Server-like load threads: JSON encoding and SQLite chunk writes."""

    def __init__(self, runner: Any, db_path: Path) -> None:
        self.runner = runner
        self.samples: queue.Queue[Any] = runner.samples if runner is not None else queue.Queue()
        self.db_path = db_path
        self.stop = threading.Event()
        self.threads = [
            threading.Thread(target=self._status_json, name="load-status", daemon=True),
            threading.Thread(target=self._telemetry_json, name="load-telemetry", daemon=True),
            threading.Thread(target=self._sqlite, name="load-sqlite", daemon=True),
        ]
        self.counts = {"status": 0, "telemetry": 0, "chunks": 0}

    def start(self) -> None:
        for th in self.threads:
            th.start()

    def join(self) -> None:
        self.stop.set()
        for th in self.threads:
            th.join(5.0)

    def _snapshot(self) -> dict[str, Any]:
        if self.runner is None:
            return {"state": "idle", "q_rad": -0.8, "q_des_rad": -0.8, "tau_nm": 0.0, "kp": 300.0}
        snap: dict[str, Any] = self.runner.snapshot()
        return snap

    def _status_json(self) -> None:
        while not self.stop.is_set():
            snap = self._snapshot()
            if self.runner is not None:
                snap["timing"] = self.runner.timing().as_dict()
            json.dumps(snap)
            self.counts["status"] += 1
            time.sleep(0.002)

    def _telemetry_json(self) -> None:
        while not self.stop.is_set():
            msg = json.dumps({"type": "state", **self._snapshot()})
            for _ in range(10):
                msg.encode()
            self.counts["telemetry"] += 1
            time.sleep(0.02)

    def _sqlite(self) -> None:
        con = sqlite3.connect(self.db_path)
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("CREATE TABLE IF NOT EXISTS chunks (id INTEGER PRIMARY KEY, n INTEGER, data BLOB)")
        buf: list[Any] = []
        last = time.monotonic()
        while not self.stop.is_set():
            with contextlib.suppress(queue.Empty):
                buf.append(self.samples.get(timeout=0.05))
            while True:
                try:
                    buf.append(self.samples.get_nowait())
                except queue.Empty:
                    break
            if time.monotonic() - last >= 0.25 and buf:
                arr = np.asarray(buf, dtype=np.float32)
                with con:
                    con.execute("INSERT INTO chunks (n, data) VALUES (?, ?)", (len(buf), arr.tobytes()))
                self.counts["chunks"] += 1
                buf = []
                last = time.monotonic()
        con.close()


def run_case(backend: str, seconds: float, loaded: bool, tmp: Path, *, child_process: bool = False) -> dict[str, Any]:
    """The real runner on ``backend`` for ``seconds``, with or without load.

    With ``child_process`` the loop runs in a process of its own
    (:class:`ProcessSessionRunner`) and the load threads stay in this one, as in the
    server.
    """
    plant = subject_preset("A").plant()
    cfg = RunConfig(controller=controller_preset("apsmc"), trajectory=Sine(duration_s=seconds + 5.0))
    runner: Any
    if child_process:
        runner = ProcessSessionRunner(
            backend, {"plant": plant, "initial_angle_rad": -0.8}, cfg, sample_queue=queue.Queue(maxsize=200000)
        )
    else:
        act = create_actuator(backend, plant=plant, initial_angle_rad=-0.8)
        runner = SessionRunner(act, cfg, sample_queue=queue.Queue(maxsize=200000))
    load = Load(runner, tmp / f"{backend}.sqlite3") if loaded else None
    runner.start()
    if load is not None:
        load.start()
    else:
        drainer = threading.Thread(target=_drain, args=(runner,), daemon=True)
        drainer.start()
    time.sleep(seconds)
    runner.stop("benchmark done")
    runner.join(10.0)
    stats: dict[str, Any] = runner.timing().as_dict()
    if load is not None:
        load.join()
        stats["load_counts"] = dict(load.counts)
    stats["outcome"] = str(runner.outcome)
    stats["reason"] = runner.reason
    return stats


def _drain(runner: Any) -> None:
    while not runner.finished.is_set():
        with contextlib.suppress(queue.Empty):
            runner.samples.get(timeout=0.1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="duration of each case")
    parser.add_argument("--backends", default="sim,can-emulated", help="comma-separated backends")
    args = parser.parse_args()
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        results["bare"] = bare_loop(args.seconds)
        results["bare+load"] = bare_loop(args.seconds, Load(None, tmp / "bare.sqlite3"))
        for backend in args.backends.split(","):
            results[backend] = run_case(backend, args.seconds, False, tmp)
            results[f"{backend}+load"] = run_case(backend, args.seconds, True, tmp)
            results[f"process:{backend}+load"] = run_case(backend, args.seconds, True, tmp, child_process=True)
    bare_p99 = max(results["bare"]["lateness_p99_us"], 1e-3)
    bare_load_p99 = max(results["bare+load"]["lateness_p99_us"], 1e-3)
    print(
        f"{'case':<20} {'rate Hz':>9} {'p50 us':>8} {'p99 us':>8} {'max us':>9} {'missed':>7} "
        f"{'p99/bare':>9} {'p99/bare+load':>14}"
    )
    for name, r in results.items():
        r["p99_ratio_to_bare"] = r["lateness_p99_us"] / bare_p99
        r["p99_ratio_to_bare_loaded"] = r["lateness_p99_us"] / bare_load_p99
        print(
            f"{name:<20} {r['achieved_rate_hz']:9.1f} {r['lateness_p50_us']:8.1f} {r['lateness_p99_us']:8.1f} "
            f"{r['lateness_max_us']:9.1f} {r['missed_ticks']:7d} {r['p99_ratio_to_bare']:9.2f} "
            f"{r['p99_ratio_to_bare_loaded']:14.2f}"
        )
    print(f"realtime priority granted: {results['bare']['realtime_priority']}")
    targets = {
        "no_missed_ticks": all(r["missed_ticks"] == 0 for r in results.values()),
        "p99_under_200us": all(r["lateness_p99_us"] < 200 for r in results.values()),
        "loaded_p99_within_2x_bare": all(
            r["p99_ratio_to_bare"] <= 2.0 for n, r in results.items() if n.endswith("+load") and n != "bare+load"
        ),
        "loaded_p99_within_2x_bare_loaded": all(
            r["p99_ratio_to_bare_loaded"] <= 2.0 for n, r in results.items() if n.endswith("+load") and n != "bare+load"
        ),
    }
    print("targets: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in targets.items()))
    print(json.dumps({"seconds": args.seconds, "cases": results, "targets": targets}))


if __name__ == "__main__":
    main()
