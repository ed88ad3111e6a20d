"""API load while a session runs: status polling, telemetry fan-out, and the loop's timing.

Starts the server in its own process (``python -m server``, simulated leg, a temporary
database, the 3D view on), starts a 1 kHz session, then for ``--seconds`` runs
``--clients`` concurrent loopback HTTP clients (one ``httpx.AsyncClient`` each, polling
``GET /api/status`` on a schedule that adds up to ``--rate`` requests/s, or back to
back with ``--rate 0`` to find the saturation throughput) and ``--ws-clients`` WebSocket clients on
``/ws/telemetry``. The load generator is a second process on the same machine, so both
compete for the same CPUs (say how many when quoting figures); it lowers its own
priority (``--client-nice``, default 10) so that it does not starve the server as
clients on other machines would not. The 1-minute load average at the end is printed:
other processes on the machine change the figures a lot.

Prints requests/s, p50/p99/max latency, the telemetry rate per client, and the loop's
timing under that load (from the session's END event: p99 lateness, missed ticks,
worst streak). The last line is one JSON object.

Targets: 500 requests/s with p99 under 20 ms, 10 telemetry clients, no missed tick.

Usage: ``python benchmarks/api_load.py [--seconds 30] [--clients 20] [--ws-clients 10]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # testbed/ is the repository's, not installed

from testbed.servers import clean_env, free_port, wait_until_healthy  # noqa: E402


def start_server(db: Path, port: int, *, viewer: bool = True) -> subprocess.Popen[bytes]:
    """``orthosis serve`` on ``port`` with ``db``; returns once it answers."""
    cmd = [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--db", str(db), "--viser-port", "0"]
    if not viewer:
        cmd.append("--no-viewer")
    proc = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_until_healthy(proc, f"http://127.0.0.1:{port}")
    return proc


class Window:
    """The measured window: every client connects and warms up first, then all start."""

    def __init__(self, clients: int, seconds: float) -> None:
        self.seconds = seconds
        self._pending = clients
        self._go = asyncio.Event()
        self.start_s = 0.0
        self.stop_s = 0.0

    async def ready(self) -> None:
        """Called by each client once connected; returns when the window opens."""
        self._pending -= 1
        if self._pending <= 0:
            self.open()
        await self._go.wait()

    def open(self) -> None:
        """Open the window now."""
        if not self._go.is_set():
            self.start_s = time.monotonic()
            self.stop_s = self.start_s + self.seconds
            self._go.set()


async def poll_status(
    url: str, window: Window, period_s: float, offset_s: float, latencies: list[float], errors: list[int]
) -> None:
    """One client: GET /api/status every ``period_s`` (0: back to back) within the window.

    The connection is opened (and one request answered) before the window opens, so
    connection set-up is not measured. Requests are sent on a fixed schedule; a client
    that falls behind sends the next one at once but does not burst to catch up. The
    clients' schedules are staggered by ``offset_s`` so the offered load is even.
    Answers after the window closed are not counted.
    """
    async with httpx.AsyncClient(base_url=url, timeout=10) as client:
        await client.get("/api/status")
        await window.ready()
        next_s = window.start_s + offset_s - period_s
        while time.monotonic() < window.stop_s:
            if period_s > 0:
                next_s += period_s
                delay = next_s - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                else:
                    next_s = time.monotonic()
            t0 = time.perf_counter()
            r = await client.get("/api/status")
            if time.monotonic() > window.stop_s:
                break
            latencies.append(time.perf_counter() - t0)
            if r.status_code != 200:
                errors.append(r.status_code)


async def watch_telemetry(url: str, window: Window, counts: list[int], index: int) -> None:
    """One WebSocket client: count state messages within the window."""
    async with websockets.connect(url, max_size=None, close_timeout=1) as ws:
        await ws.recv()
        await window.ready()
        while time.monotonic() < window.stop_s:
            try:
                message = await asyncio.wait_for(ws.recv(), timeout=max(0.01, window.stop_s - time.monotonic()))
            except TimeoutError:
                break
            if '"type":"state"' in message and time.monotonic() <= window.stop_s:
                counts[index] += 1


async def load(url: str, ws_url: str, seconds: float, n_http: int, n_ws: int, rate: float) -> dict[str, Any]:
    """Run the load (``rate`` requests/s in total, 0: as fast as possible); returns the client-side figures."""
    latencies: list[float] = []
    errors: list[int] = []
    counts = [0] * n_ws
    window = Window(n_http + n_ws, seconds)
    if n_http + n_ws == 0:
        window.open()
    period_s = n_http / rate if rate > 0 else 0.0
    tasks = [poll_status(url, window, period_s, i * period_s / n_http, latencies, errors) for i in range(n_http)]
    tasks += [watch_telemetry(ws_url, window, counts, i) for i in range(n_ws)]
    await asyncio.gather(*tasks)
    await asyncio.sleep(max(0.0, window.stop_s - time.monotonic()))  # also without any client: a baseline
    elapsed = window.seconds
    rates = [c / elapsed for c in counts]
    lat_ms = np.asarray(latencies) * 1e3
    return {
        "seconds": round(elapsed, 2),
        "http_clients": n_http,
        "offered_rate_per_s": rate or None,
        "ws_clients": n_ws,
        "requests": len(latencies),
        "errors": len(errors),
        "requests_per_s": round(len(latencies) / elapsed, 1),
        "latency_p50_ms": round(float(np.percentile(lat_ms, 50)), 2) if len(lat_ms) else None,
        "latency_p99_ms": round(float(np.percentile(lat_ms, 99)), 2) if len(lat_ms) else None,
        "latency_max_ms": round(float(lat_ms.max()), 2) if len(lat_ms) else None,
        "telemetry_hz_min": round(min(rates), 1) if rates else None,
        "telemetry_hz_mean": round(float(np.mean(rates)), 1) if rates else None,
    }


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0, help="load duration (default 30)")
    p.add_argument("--clients", type=int, default=20, help="concurrent HTTP clients polling /api/status (20)")
    p.add_argument(
        "--rate", type=float, default=500.0, help="total requests/s the clients send (default 500; 0: back to back)"
    )
    p.add_argument("--ws-clients", type=int, default=10, help="telemetry WebSocket clients (10)")
    p.add_argument(
        "--client-nice",
        type=int,
        default=10,
        help="niceness of the load generator once the server runs (default 10): real clients are on other machines",
    )
    p.add_argument("--no-viewer", action="store_true", help="run the server without the 3D view (diagnosis)")
    return p.parse_args(argv)


def _loaded_session(
    url: str, ws_url: str, args: argparse.Namespace
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Run a session under the load; the client-side figures, the loop's timing before the load, the session."""
    with httpx.Client(base_url=url, timeout=10) as c:
        subject = c.post("/api/subjects", json={"code": "BENCH", "body_mass_kg": 70, "height_m": 1.75}).json()
        body = {
            "subject_id": subject["id"],
            "trajectory": {"kind": "sine", "duration_s": args.seconds + 30},
            # Keep the session alive through stalls so they are counted, not fatal.
            "safety": {"max_stall_s": 1.0},
        }
        session = c.post("/api/sessions", json=body).json()
        time.sleep(1.0)
        before = c.get("/api/status").json()["timing"]
        client_side = asyncio.run(load(url, ws_url, args.seconds, args.clients, args.ws_clients, args.rate))
        c.post(f"/api/sessions/{session['id']}/stop")
        deadline = time.monotonic() + 10
        while c.get("/api/status").json()["state"] not in ("idle", "faulted"):
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)
        return client_side, before, c.get(f"/api/sessions/{session['id']}").json()


def _report(result: dict[str, Any], args: argparse.Namespace) -> None:
    offered = f"offered {args.rate:g}/s" if args.rate else "back to back"
    print(
        f"HTTP: {result['requests_per_s']} req/s ({offered}) from {args.clients} clients, "
        f"p50 {result['latency_p50_ms']} ms, p99 {result['latency_p99_ms']} ms, max {result['latency_max_ms']} ms, "
        f"{result['errors']} errors"
    )
    print(
        f"telemetry: {args.ws_clients} clients, {result['telemetry_hz_min']}-{result['telemetry_hz_mean']} "
        "messages/s per client (min-mean)"
    )
    print(
        f"loop: {result['loop_rate_hz']} Hz, lateness p50 {result['loop_lateness_p50_us']} us, "
        f"p99 {result['loop_lateness_p99_us']} us, max {result['loop_lateness_max_us']} us, "
        f"missed {result['loop_missed_ticks']} ticks of {result['loop_ticks']} "
        f"(worst streak {result['loop_worst_missed_streak']}), SCHED_FIFO {result['realtime_priority']}"
    )


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures (last line: JSON)."""
    args = _parse(argv)
    port = free_port()
    url, ws_url = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}/ws/telemetry"
    with tempfile.TemporaryDirectory() as tmp:
        proc = start_server(Path(tmp) / "bench.sqlite3", port, viewer=not args.no_viewer)
        if args.client_nice:
            os.nice(args.client_nice)  # the server started at normal priority
        try:
            client_side, before, info = _loaded_session(url, ws_url, args)
        finally:
            proc.terminate()
            proc.wait(20)
    timing = info["summary"]["timing"]
    result = {
        **client_side,
        "session_status": info["status"],
        "loop_ticks": timing.get("ticks"),
        "loop_missed_ticks": timing.get("missed_ticks"),
        "loop_missed_ticks_before_load": before.get("missed_ticks"),
        "loop_late_ticks": timing.get("late_ticks"),
        "loop_worst_missed_streak": timing.get("worst_missed_streak"),
        "loop_lateness_p50_us": round(timing.get("lateness_p50_us", 0.0), 1),
        "loop_lateness_p99_us": round(timing.get("lateness_p99_us", 0.0), 1),
        "loop_lateness_max_us": round(timing.get("lateness_max_us", 0.0), 1),
        "loop_rate_hz": round(timing.get("achieved_rate_hz", 0.0), 1),
        "realtime_priority": timing.get("realtime_priority"),
        "cpus": os.cpu_count(),
        "client_nice": args.client_nice,
        "viewer": not args.no_viewer,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    _report(result, args)
    result["targets_met"] = (
        result["requests_per_s"] >= 0.98 * 500
        and (result["latency_p99_ms"] or 1e9) < 20
        and result["loop_missed_ticks"] == 0
    )
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
