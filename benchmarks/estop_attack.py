"""E-stop under attack: request to the loop's END while each attack of the hardening issue runs.

Starts ``orthosis serve --token ...`` (simulated leg, temporary database, no 3D view) in
a process of its own, first sends ``--fuzz-heads`` mutated request heads (100,000 by
default) to the e-stop port and checks that it still accepts an e-stop, then for each
attack, in a process of its own beside the server, runs ``--repeats`` sessions (a long
hold) and e-stops each the way the page does: the e-stop port and the app's own
``POST /api/estop`` at once, with the right token, the first 202 confirming it. The loop
stamps its END event with the wall clock, so ``end_ms`` = END's ``wall_time`` - the time
the e-stop was sent (the e-stop's own safe stop is 20 ms of it).

Attacks (all on loopback, bounded, ending by themselves):

- ``none``: nothing (the same run's baseline);
- ``fuzz``: mutated heads sent to the e-stop port back to back;
- ``guesser``: wrong tokens at 20 requests/s to both ports;
- ``dribble``: 520 connections dribbling a request head to the main port, reopened;
- ``sockets``: 200 telemetry WebSockets opened and held (the server admits 32);
- ``pdfs``: 16 clients asking for a long session's report back to back;
- ``identify``: 200 identification requests for one long session.

Target: every e-stop confirmed, ``end_ms`` p99 at most 50 ms under every attack.

Usage: ``python benchmarks/estop_attack.py [--repeats 10] [--fuzz-heads 100000]``; the
last line of the output is a JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # testbed/ is the repository's, not installed

from testbed.servers import clean_env, free_ports, wait_until_healthy  # noqa: E402

TOKEN = "estop-attack-benchmark-token"
AUTH = {"authorization": f"Bearer {TOKEN}"}
HOLD = {"kind": "hold", "angle_rad": -1.0, "duration_s": 600}
TOLERANT = {"max_stall_s": 0.25, "feedback_timeout_s": 0.25}
ATTACKS = ("none", "fuzz", "guesser", "dribble", "sockets", "pdfs", "identify")
VALID_HEAD = b"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer wrong\r\n"


def mutated_head(rng: random.Random) -> bytes:
    head = bytearray(VALID_HEAD)
    for _ in range(rng.randint(1, 8)):
        i = rng.randrange(len(head))
        r = rng.random()
        if r < 0.4:
            head[i] = rng.randrange(256)
        elif r < 0.7:
            head.insert(i, rng.choice(b"[]:%@/\\\x00\xb2\xff \t\r\n"))
        else:
            del head[i]
    return bytes(head) + b"\r\n\r\n"


def send_head(port: int, head: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(head)
        with contextlib.suppress(OSError):
            return s.recv(256)
    return b""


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


def stats(values: list[float]) -> dict[str, float]:
    """p50, p99 and max, rounded to 0.1 ms."""
    a = np.asarray(values)
    return {
        k: round(float(v), 1)
        for k, v in (("p50", np.percentile(a, 50)), ("p99", np.percentile(a, 99)), ("max", a.max()))
    }


# ----- the attacks, each in a process of its own ---------------------------------------


def _fuzz(estop_port: int, stop: threading.Event, counts: list[int]) -> None:
    rng = random.Random(7)
    while not stop.is_set():
        with contextlib.suppress(OSError):
            send_head(estop_port, mutated_head(rng))
            counts[0] += 1


def _guesser(port: int, estop_port: int, stop: threading.Event, counts: list[int]) -> None:
    with httpx.Client(timeout=5) as c:
        i = 0
        while not stop.is_set():
            for p in (port, estop_port):
                with contextlib.suppress(httpx.HTTPError):
                    c.post(f"http://127.0.0.1:{p}/api/estop", headers={"authorization": f"Bearer guess-{i}"})
                    counts[0] += 1
            i += 1
            time.sleep(0.05)


def _dribble(port: int, stop: threading.Event, counts: list[int]) -> None:
    socks: list[socket.socket] = []
    while not stop.is_set():
        while len(socks) < 520 and not stop.is_set():
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=2)
                s.sendall(b"GET /api/status HTTP/1.1\r\nHo")
                socks.append(s)
                counts[0] += 1
            except OSError:
                break
        alive = []
        for s in socks:
            try:
                s.sendall(b"s")
                alive.append(s)
            except OSError:
                s.close()
        socks = alive
        stop.wait(0.5)
    for s in socks:
        s.close()


def _sockets(port: int, stop: threading.Event, counts: list[int]) -> None:
    import websockets

    async def hold() -> None:
        opened = []
        for _ in range(200):
            with contextlib.suppress(Exception):
                opened.append(
                    await websockets.connect(
                        f"ws://127.0.0.1:{port}/ws/telemetry", additional_headers=AUTH, open_timeout=5
                    )
                )
                counts[0] += 1
        while not stop.is_set():
            await asyncio.sleep(0.1)
        await asyncio.gather(*(ws.close() for ws in opened), return_exceptions=True)

    asyncio.run(hold())


def _pdfs(port: int, session_id: int, stop: threading.Event, counts: list[int]) -> None:
    def loop() -> None:
        with httpx.Client(timeout=60, headers=AUTH) as c:
            while not stop.is_set():
                with contextlib.suppress(httpx.HTTPError):
                    c.get(f"http://127.0.0.1:{port}/api/sessions/{session_id}/report.pdf")
                    counts[0] += 1

    threads = [threading.Thread(target=loop) for _ in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def _identify(port: int, session_id: int, stop: threading.Event, counts: list[int]) -> None:
    with httpx.Client(timeout=30, headers=AUTH) as c:
        for _ in range(200):
            if stop.is_set():
                return
            with contextlib.suppress(httpx.HTTPError):
                c.post(f"http://127.0.0.1:{port}/api/sessions/{session_id}/identifications")
                counts[0] += 1
        stop.wait()


def run_attack(kind: str, port: int, estop_port: int, session_id: int, stop: Any, done: Any) -> None:
    """Entry of the attack's process: run ``kind`` until ``stop`` is set, then report its count."""
    local_stop = threading.Event()
    counts = [0]
    targets = {
        "none": lambda: local_stop.wait(),
        "fuzz": lambda: _fuzz(estop_port, local_stop, counts),
        "guesser": lambda: _guesser(port, estop_port, local_stop, counts),
        "dribble": lambda: _dribble(port, local_stop, counts),
        "sockets": lambda: _sockets(port, local_stop, counts),
        "pdfs": lambda: _pdfs(port, session_id, local_stop, counts),
        "identify": lambda: _identify(port, session_id, local_stop, counts),
    }
    worker = threading.Thread(target=targets[kind], daemon=True)
    worker.start()
    ready_by = time.monotonic() + 20
    while kind != "none" and counts[0] == 0 and time.monotonic() < ready_by:
        time.sleep(0.01)
    done.send("ready")  # the attack is under way
    stop.wait(600)
    local_stop.set()
    worker.join(30)
    done.send(counts[0])


class Attack:
    """An attack in a process of its own, for the duration of a ``with`` block."""

    def __init__(self, kind: str, port: int, estop_port: int, session_id: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._stop = ctx.Event()
        self._ours, theirs = ctx.Pipe()
        self._process = ctx.Process(target=run_attack, args=(kind, port, estop_port, session_id, self._stop, theirs))
        self.requests = 0

    def __enter__(self) -> Attack:
        self._process.start()
        if self._ours.poll(60):
            self._ours.recv()  # "ready"
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        if self._ours.poll(60):
            self.requests = int(self._ours.recv())
        self._process.join(30)
        if self._process.is_alive():
            self._process.kill()


# ----- the e-stop, the page's way ------------------------------------------------------


def page_estop(port: int, estop_port: int) -> tuple[float, bool]:
    """Both paths at once with the right token; (time sent, whether either confirmed within 1 s)."""
    head = (
        f"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAuthorization: Bearer {TOKEN}\r\n"
        "Content-Length: 0\r\nConnection: close\r\n\r\n"
    ).encode()
    with ThreadPoolExecutor(2) as pool:
        sent_s = time.time()
        futures = [pool.submit(send_head, p, head) for p in (estop_port, port)]
        confirmed = False
        deadline = time.monotonic() + 1.0
        for f in futures:
            with contextlib.suppress(Exception):
                if f.result(timeout=max(0.0, deadline - time.monotonic())).startswith(b"HTTP/1.1 202"):
                    confirmed = True
    return sent_s, confirmed


def one_estop(
    client: httpx.Client, subject_id: int, port: int, estop_port: int, kind: str, long_id: int
) -> dict[str, Any]:
    r = client.post("/api/sessions", json={"subject_id": subject_id, "trajectory": HOLD, "safety": TOLERANT})
    r.raise_for_status()
    session_id = int(r.json()["id"])
    wait_state(client, ("running",))
    time.sleep(0.3)
    with Attack(kind, port, estop_port, long_id) as attack:
        time.sleep(1.5)
        sent_s, confirmed = page_estop(port, estop_port)
        time.sleep(0.3)
    wait_state(client, ("estopped", "faulted", "idle"), timeout_s=60)
    events = {e["kind"]: e for e in client.get(f"/api/sessions/{session_id}/events").json()}
    end = events.get("end")
    return {
        "confirmed": confirmed,
        "estopped": client.get(f"/api/sessions/{session_id}").json()["status"] == "estopped",
        "end_ms": 1000 * (end["wall_time"] - sent_s) if end else float("inf"),
        "attack_requests": attack.requests,
    }


def long_session(client: httpx.Client, subject_id: int) -> int:
    sine = {"kind": "sine", "centre_rad": -0.8, "amplitude_rad": 0.4, "period_s": 2.0, "duration_s": 30}
    r = client.post("/api/sessions", json={"subject_id": subject_id, "trajectory": sine, "safety": TOLERANT})
    r.raise_for_status()
    wait_state(client, ("idle", "faulted", "estopped"), timeout_s=90)
    return int(r.json()["id"])


def fuzz_phase(port: int, estop_port: int, heads: int) -> dict[str, Any]:
    rng = random.Random(1)
    t0 = time.monotonic()
    answered = 0
    for _ in range(heads):
        with contextlib.suppress(OSError):
            if send_head(estop_port, mutated_head(rng)):
                answered += 1
    listener_ok = send_head(estop_port, f"POST /api/estop HTTP/1.1\r\nHost: 127.0.0.1\r\n{AUTH_LINE}\r\n\r\n".encode())
    return {
        "heads": heads,
        "answered": answered,
        "seconds": round(time.monotonic() - t0, 1),
        "listener_accepts_after": listener_ok.startswith(b"HTTP/1.1 202"),
    }


AUTH_LINE = f"Authorization: Bearer {TOKEN}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--fuzz-heads", type=int, default=100_000)
    parser.add_argument("--attacks", default=",".join(ATTACKS))
    args = parser.parse_args()
    port, estop_port = free_ports(2)
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--estop-port", str(estop_port)]
        cmd += ["--db", str(Path(tmp) / "bench.sqlite3"), "--no-viewer", "--log-level", "error", "--token", TOKEN]
        proc = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_until_healthy(proc, f"http://127.0.0.1:{port}")
            with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60, headers=AUTH) as client:
                r = client.post("/api/subjects", json={"code": "BENCH", "body_mass_kg": 70, "height_m": 1.75})
                subject_id = int(r.json()["id"])
                long_id = long_session(client, subject_id)
                fuzz = fuzz_phase(port, estop_port, args.fuzz_heads)
                print(f"fuzz phase: {fuzz}", flush=True)
                for kind in args.attacks.split(","):
                    runs = [one_estop(client, subject_id, port, estop_port, kind, long_id) for _ in range(args.repeats)]
                    results[kind] = {
                        "confirmed": sum(r["confirmed"] for r in runs),
                        "estopped": sum(r["estopped"] for r in runs),
                        "runs": len(runs),
                        "end_ms": stats([r["end_ms"] for r in runs]),
                        "attack_requests_per_run": round(sum(r["attack_requests"] for r in runs) / len(runs), 1),
                    }
                    print(f"{kind:9s} {results[kind]}", flush=True)
                health = client.get("/api/health").json()["estop_listener"]
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    all_confirmed = all(r["confirmed"] == r["runs"] and r["estopped"] == r["runs"] for r in results.values())
    worst_p99 = max(r["end_ms"]["p99"] for r in results.values())
    summary = {
        "benchmark": "estop_attack",
        "repeats": args.repeats,
        "fuzz_phase": fuzz,
        "attacks": results,
        "listener": health,
        "every_estop_confirmed": all_confirmed,
        "end_ms_worst_p99": worst_p99,
        "target_end_ms_p99": 50.0,
        "met": all_confirmed and worst_p99 <= 50.0 and fuzz["listener_accepts_after"],
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
    }
    print(json.dumps(summary))
    return 0 if summary["met"] else 1


if __name__ == "__main__":
    sys.exit(main())
