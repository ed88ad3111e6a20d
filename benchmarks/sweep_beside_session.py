"""The control loop's timing with and without a population sweep running beside it.

Starts the server as a user would (``python -m orthosis serve``, simulated leg, no 3D
view, a temporary database), then runs the same ``--seconds`` sine session (APSMC,
subject A's plant) alternately without and with a sweep running: the sweep is started
through the REST API (``POST /api/sweeps``, a population around subject A, every
non-ideality of the example on, enough cases to outlast the session) and is computing
before the session starts (its worker has finished at least one chunk); it is cancelled
after the session. ``--repeats`` pairs, in the order without, with, without, with...

Per session: p50 / p99 / max lateness, missed ticks and worst streak from the session's
stored timing (the loop's own figures), and for the sweep runs the chunks the sweep
finished during the session (it must be computing all along, else the comparison says
nothing). The baseline is measured in the same run, on the same server.

Target: the loop's p99 lateness with a sweep within 2x of the same session without
(median over the repeats of each), no missed ticks. The last line is one JSON object.

Usage: ``python benchmarks/sweep_beside_session.py [--seconds 20] [--repeats 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # testbed/ is the repository's, not installed

from testbed.servers import clean_env, free_port, wait_until_healthy  # noqa: E402

SWEEP: dict[str, Any] = {
    "sweep": {"cases": 20000, "chunk_size": 20, "seed": 1},
    "subjects": {"A": {"around": "A", "spread": 0.2}},
    "parameters": {
        "nonideal.actuator_delay_s": {"dist": "uniform", "min": 0.0, "max": 0.003},
        "nonideal.torque_bandwidth_hz": {"dist": "uniform", "min": 50.0, "max": 500.0},
        "nonideal.backlash_rad": {"dist": "uniform", "min": 0.0, "max": 0.01},
        "nonideal.can_drop_probability": {"dist": "uniform", "min": 0.0, "max": 0.02},
        "nonideal.random_bursts_per_s": {"dist": "uniform", "min": 0.0, "max": 0.5},
    },
}
"""A sweep much longer than a session (it is cancelled once the session has ended)."""


def start_server(db: Path, port: int) -> subprocess.Popen[bytes]:
    """``python -m orthosis serve`` on ``port``; returns once it answers."""
    cmd = [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--db", str(db), "--no-viewer"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_until_healthy(proc, f"http://127.0.0.1:{port}", timeout_s=60.0)
    return proc


def run_session(c: httpx.Client, subject_id: int, seconds: float) -> dict[str, Any]:
    """One sine session of ``seconds``; its stored timing and outcome."""
    body = {
        "subject_id": subject_id,
        "controller": {"kind": "apsmc", "preset": "default"},
        "trajectory": {"kind": "sine", "duration_s": seconds},
        "safety": {"max_stall_s": 1.0},  # a stall is counted, not fatal
    }
    r = c.post("/api/sessions", json=body)
    r.raise_for_status()
    sid = r.json()["id"]
    deadline = time.monotonic() + seconds + 60
    while c.get("/api/status").json()["state"] not in ("idle", "faulted"):
        if time.monotonic() > deadline:
            raise RuntimeError("the session did not end")
        time.sleep(0.2)
    info = c.get(f"/api/sessions/{sid}").json()
    t = info["summary"]["timing"]
    return {
        "session_id": sid,
        "status": info["status"],
        "ticks": t.get("ticks"),
        "missed_ticks": t.get("missed_ticks"),
        "worst_missed_streak": t.get("worst_missed_streak"),
        "lateness_p50_us": t.get("lateness_p50_us"),
        "lateness_p99_us": t.get("lateness_p99_us"),
        "lateness_max_us": t.get("lateness_max_us"),
        "realtime_priority": t.get("realtime_priority"),
    }


def _wait_sweep(c: httpx.Client, sweep_id: int, done_at_least: int, timeout_s: float = 120.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        s: dict[str, Any] = c.get(f"/api/sweeps/{sweep_id}").json()
        if s["state"] not in ("starting", "running"):
            raise RuntimeError(f"the sweep ended early: {s}")
        if (s["done"] or 0) >= done_at_least:
            return s
        if time.monotonic() > deadline:
            raise RuntimeError("the sweep did not start computing")
        time.sleep(0.2)


def run_with_sweep(c: httpx.Client, subject_id: int, seconds: float) -> dict[str, Any]:
    """The session with a sweep computing beside it; the sweep is cancelled afterwards."""
    r = c.post("/api/sweeps", json=SWEEP)
    r.raise_for_status()
    sweep_id = r.json()["id"]
    before = _wait_sweep(c, sweep_id, 1)
    session = run_session(c, subject_id, seconds)
    after = c.get(f"/api/sweeps/{sweep_id}").json()
    c.post(f"/api/sweeps/{sweep_id}/cancel")
    deadline = time.monotonic() + 30
    while c.get(f"/api/sweeps/{sweep_id}").json()["state"] in ("running", "cancelling"):
        if time.monotonic() > deadline:
            break
        time.sleep(0.2)
    c.delete(f"/api/sweeps/{sweep_id}")
    session["sweep"] = {
        "id": sweep_id,
        "worker_pid": before["pid"],
        "priority": before["priority"],
        "chunks_during_session": (after["done"] or 0) - (before["done"] or 0),
        "state_at_session_end": after["state"],
    }
    return session


def _median(runs: list[dict[str, Any]], key: str) -> float:
    return float(statistics.median(r[key] for r in runs))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=20.0, help="length of each session")
    p.add_argument("--repeats", type=int, default=2, help="pairs of sessions (without, with)")
    args = p.parse_args(argv)
    port = free_port()
    load_before = os.getloadavg()[0]
    without: list[dict[str, Any]] = []
    with_sweep: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        proc = start_server(Path(tmp) / "bench.sqlite3", port)
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as c:
                subject = c.post("/api/subjects", json={"code": "BENCH", "body_mass_kg": 70, "height_m": 1.75})
                subject_id = subject.json()["id"]
                for i in range(args.repeats):
                    without.append(run_session(c, subject_id, args.seconds))
                    with_sweep.append(run_with_sweep(c, subject_id, args.seconds))
                    a, b = without[-1], with_sweep[-1]
                    chunks = b["sweep"]["chunks_during_session"]
                    print(f"pair {i + 1}: p99 without {a['lateness_p99_us']:.1f} us, "
                          f"with a sweep {b['lateness_p99_us']:.1f} us ({chunks} chunks meanwhile)")  # fmt: skip
        finally:
            proc.terminate()
            proc.wait(30)
    p99_without = _median(without, "lateness_p99_us")
    p99_with = _median(with_sweep, "lateness_p99_us")
    ratio = p99_with / max(p99_without, 1e-3)
    targets = {
        "p99_with_sweep_within_2x": ratio <= 2.0,
        "no_missed_ticks": all(r["missed_ticks"] == 0 for r in without + with_sweep),
        "sweep_computed_during_every_session": all(r["sweep"]["chunks_during_session"] > 0 for r in with_sweep),
    }
    print(f"{'case':<14} {'p50 us':>8} {'p99 us':>8} {'max us':>9} {'missed':>7}")
    for name, runs in (("without", without), ("with sweep", with_sweep)):
        for r in runs:
            print(f"{name:<14} {r['lateness_p50_us']:8.1f} {r['lateness_p99_us']:8.1f} {r['lateness_max_us']:9.1f} "
                  f"{r['missed_ticks']:7d}")  # fmt: skip
    print(f"median p99: without {p99_without:.1f} us, with a sweep {p99_with:.1f} us, ratio {ratio:.2f}")
    print(f"cores {os.cpu_count()}, load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after")
    print("targets: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in targets.items()))
    summary = {
        "seconds": args.seconds,
        "repeats": args.repeats,
        "cpu_count": os.cpu_count(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg()[0],
        "without": without,
        "with_sweep": with_sweep,
        "p99_without_us": p99_without,
        "p99_with_sweep_us": p99_with,
        "p99_ratio": ratio,
        "targets": targets,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
