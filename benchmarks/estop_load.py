"""E-stop latency under load: from the request to the loop's END, via the e-stop listener.

Starts the server in its own process (``python -m orthosis serve``, simulated leg, a
temporary database, no 3D view), records a 15 s session for the history load, then for
each load (``benchmarks/estop_loads.py``: 10 clients posting 1 MB bodies; 10 clients
posting bodies at the limit, parsed; 100 idle slow connections; 50 concurrent history
fetches) runs ``--repeats`` times: start a session (a long hold), start the load in a
process of its own, wait ``--settle-s``, send ``POST /api/estop`` to the listener
(``--via app``: the app's route) on a raw socket, then read the session's events. The
loop stamps its ESTOP and END events with the wall clock (``wall_time``), so

- ``reach_ms`` = ESTOP's ``wall_time`` - the time the request was sent: how long the
  e-stop took to reach the loop;
- ``end_ms`` = END's ``wall_time`` - the time the request was sent: the above plus the
  e-stop's safe stop (``2 estop_ramp_s + estop_damping_s`` = 20 ms by default) and the
  actuator's stop.

The load runs at normal priority next to the server on the same 2 vCPUs. Prints one
line per load and, as its last line, one JSON object with p50/p99/max of both per load.

Target: ``end_ms`` p99 under 50 ms in every load.

Usage: ``python benchmarks/estop_load.py [--repeats 20] [--via listener|app]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # testbed/ is the repository's, not installed

from testbed.servers import clean_env, free_ports, wait_until_healthy  # noqa: E402

HOLD = {"kind": "hold", "angle_rad": -1.0, "duration_s": 600}
TOLERANT = {"max_stall_s": 0.25, "feedback_timeout_s": 0.25}


# ----- the loads, each in a process of its own ------------------------------------------
#
# posters: 10 clients posting 1 MB JSON bodies back to back (413 from the Content-Length,
#   without reading them); parsed: 10 clients posting bodies just under the limit (a 64 KB
#   JSON array parsed, then refused with 422); slow: 100 connections sending their headers
#   a byte every 0.5 s, never finishing them (reopened when closed); history: 50 clients
#   fetching a recorded session's samples back to back (15 s at full resolution, and the
#   decimated view).


def _post_bodies(port: int, body: bytes, stop: threading.Event, counts: list[int]) -> None:
    head = (
        f"POST /api/subjects HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    ).encode()
    while not stop.is_set():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                s.sendall(head)
                with contextlib.suppress(OSError):  # refused from the Content-Length: closed early
                    s.sendall(body)
                s.recv(4096)
                counts[0] += 1
        except OSError:
            time.sleep(0.01)


def _posters(port: int, stop: threading.Event, counts: list[int], body_bytes: int) -> list[threading.Thread]:
    text = json.dumps([0] * (body_bytes // 2 - 1), separators=(",", ":")).encode()
    return [threading.Thread(target=_post_bodies, args=(port, text, stop, counts)) for _ in range(10)]


def _slow_connections(port: int, stop: threading.Event, counts: list[int], n: int = 100) -> None:
    selector = selectors.DefaultSelector()
    socks: dict[int, socket.socket] = {}

    def open_one() -> None:
        s = socket.create_connection(("127.0.0.1", port), timeout=5)
        s.sendall(f"GET /api/status HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n".encode())
        s.setblocking(False)
        socks[s.fileno()] = s
        selector.register(s, selectors.EVENT_READ)
        counts[0] += 1

    for _ in range(n):
        open_one()
    while not stop.is_set():
        for key, _ in selector.select(timeout=0.5):
            s = key.fileobj
            assert isinstance(s, socket.socket)
            try:
                data = s.recv(4096)
            except OSError:
                data = b""
            if not data:  # closed by the server: open another
                selector.unregister(s)
                socks.pop(s.fileno(), None)
                s.close()
                open_one()
        for s in list(socks.values()):
            with contextlib.suppress(OSError):
                s.send(b"X")
    for s in socks.values():
        s.close()


def _history(port: int, session_id: int, stop: threading.Event, counts: list[int]) -> None:
    urls = [f"/api/sessions/{session_id}/samples?t0=0&t1=15", f"/api/sessions/{session_id}/samples?points=2000"]
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as client:
        i = 0
        while not stop.is_set():
            client.get(urls[i % 2]).raise_for_status()
            counts[0] += 1
            i += 1


def run_load(kind: str, port: int, session_id: int, stop: Any, done: Any) -> None:
    """Run load ``kind`` until ``stop`` is set; put its request count on ``done``."""
    local = threading.Event()
    counts = [0]
    threads: list[threading.Thread]
    if kind == "posters":
        threads = _posters(port, local, counts, 1024 * 1024)
    elif kind == "parsed":
        threads = _posters(port, local, counts, 64 * 1024 - 64)
    elif kind == "slow":
        threads = [threading.Thread(target=_slow_connections, args=(port, local, counts))]
    elif kind == "history":
        threads = [threading.Thread(target=_history, args=(port, session_id, local, counts)) for _ in range(50)]
    else:
        raise ValueError(kind)
    for t in threads:
        t.daemon = True
        t.start()
    stop.wait()
    local.set()
    deadline = time.monotonic() + 10.0  # requests in flight are not waited for beyond it (daemon threads)
    for t in threads:
        t.join(max(0.0, deadline - time.monotonic()))
    done.put(counts[0])


class Load:
    """A load in its own process (``with Load(...) as load:``; ``load.requests`` afterwards)."""

    def __init__(self, kind: str, port: int, session_id: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._stop = ctx.Event()
        self._done: Any = ctx.Queue()
        self._proc = ctx.Process(target=run_load, args=(kind, port, session_id, self._stop, self._done), daemon=True)
        self.requests = 0

    def __enter__(self) -> Load:
        self._proc.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        try:
            self.requests = int(self._done.get(timeout=60))
        finally:
            self._proc.join(5)
            if self._proc.is_alive():
                self._proc.kill()


KINDS = ("posters", "parsed", "slow", "history")
"""The loads, in the order the benchmark runs them."""


def start_server(db: Path, port: int, estop_port: int) -> subprocess.Popen[bytes]:
    """``orthosis serve`` on ``port`` (e-stop listener on ``estop_port``); returns once it answers."""
    cmd = [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--estop-port", str(estop_port)]
    cmd += ["--db", str(db), "--no-viewer", "--log-level", "warning"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_until_healthy(proc, f"http://127.0.0.1:{port}")
    return proc


def wait_state(client: httpx.Client, states: tuple[str, ...], timeout_s: float = 30.0) -> dict[str, Any]:
    """Poll ``/api/status`` until its state is one of ``states``."""
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = client.get("/api/status").json()
        if status["state"] in states:
            return status
        if time.monotonic() > deadline:
            raise TimeoutError(f"state stayed {status['state']}")
        time.sleep(0.05)


def send_estop(port: int) -> tuple[float, int]:
    """POST /api/estop on a raw socket; (time sent, status)."""
    request = f"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        sent_s = time.time()
        s.sendall(request.encode())
        answer = s.recv(4096)
    return sent_s, int(answer.split(b" ", 2)[1])


def record_history(client: httpx.Client, subject_id: int) -> int:
    """A finished 15 s session to fetch during the history load."""
    sine = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.4, "period_s": 2.0, "duration_s": 15}
    r = client.post("/api/sessions", json={"subject_id": subject_id, "trajectory": sine, "safety": TOLERANT})
    r.raise_for_status()
    wait_state(client, ("idle", "faulted", "estopped"), timeout_s=60)
    return int(r.json()["id"])


def one_estop(
    client: httpx.Client, subject_id: int, target_port: int, kind: str, history_id: int, settle_s: float
) -> dict[str, float]:
    """Start a session, load the server, e-stop it; the latencies in ms."""
    r = client.post("/api/sessions", json={"subject_id": subject_id, "trajectory": HOLD, "safety": TOLERANT})
    r.raise_for_status()
    session_id = int(r.json()["id"])
    wait_state(client, ("running",))
    time.sleep(0.3)  # past the fade-in
    with Load(kind, client.base_url.port or 0, history_id) as load:
        time.sleep(settle_s)
        sent_s, status = send_estop(target_port)
        if status != 202:
            raise RuntimeError(f"e-stop answered {status}")
        time.sleep(0.2)
    wait_state(client, ("estopped", "faulted", "idle"))
    events = {e["kind"]: e for e in client.get(f"/api/sessions/{session_id}/events").json()}
    return {
        "reach_ms": 1000 * (events["estop"]["wall_time"] - sent_s),
        "end_ms": 1000 * (events["end"]["wall_time"] - sent_s),
        "load_requests": float(load.requests),
    }


def stats(values: list[float]) -> dict[str, float]:
    """p50, p99 and max, rounded to 0.1 ms."""
    a = np.asarray(values)
    return {
        "p50": round(float(np.percentile(a, 50)), 1),
        "p99": round(float(np.percentile(a, 99)), 1),
        "max": round(float(a.max()), 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--settle-s", type=float, default=1.0, help="load time before the e-stop")
    parser.add_argument("--via", choices=["listener", "app"], default="listener")
    parser.add_argument("--loads", default=",".join(KINDS), help=f"comma-separated, of {', '.join(KINDS)}")
    args = parser.parse_args()
    port, estop_port = free_ports(2)
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        proc = start_server(Path(tmp) / "bench.sqlite3", port, estop_port)
        try:
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60) as client:
                r = client.post("/api/subjects", json={"code": "BENCH", "body_mass_kg": 70, "height_m": 1.75})
                subject_id = int(r.json()["id"])
                history_id = record_history(client, subject_id)
                target = estop_port if args.via == "listener" else port
                for kind in args.loads.split(","):
                    runs = [
                        one_estop(client, subject_id, target, kind, history_id, args.settle_s)
                        for _ in range(args.repeats)
                    ]
                    results[kind] = {
                        "reach_ms": stats([r["reach_ms"] for r in runs]),
                        "end_ms": stats([r["end_ms"] for r in runs]),
                        "load_requests_per_run": round(float(np.mean([r["load_requests"] for r in runs])), 1),
                    }
                    print(f"{kind:8s} reach {results[kind]['reach_ms']}  end {results[kind]['end_ms']}", flush=True)
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    worst_p99 = max(r["end_ms"]["p99"] for r in results.values())
    summary = {
        "benchmark": "estop_load",
        "via": args.via,
        "repeats": args.repeats,
        "loads": results,
        "end_ms_worst_p99": worst_p99,
        "target_end_ms_p99": 50.0,
        "met": worst_p99 < 50.0,
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
