"""The therapist's page under load: input delay and E-STOP to the server's answer.

Headless chromium (Debian's, software WebGL as on a computer without a GPU) opens the
page of a real ``orthosis serve`` (simulated leg) while a session runs, in two phases:

- ``baseline``: the 3D view off, nothing else running;
- ``loaded``: the 3D view on (its own process, at its software frame rate), and two
  CPU-bound processes beside it (a weak bedside computer).

Input delay: the time from a click's or key's event time to the moment the page's
handler runs (``performance.now() - event.timeStamp``), over clicks on the live card and
keys pressed on the page. E-STOP: from the Escape key's event time to the e-stop
listener's answer, as the page records it (``performance.measure("estop")``), one
session per press. Also the sessions' missed loop deadlines, and the page's load time
(navigation to ``data-ready``, on a page that is already cached by the server).

Targets: input delay p95 < 50 ms, E-STOP p95 < 100 ms in the loaded phase; the page
ready within a second in the baseline phase.

Usage: ``python benchmarks/page_responsiveness.py [--presses 10] [--inputs 80]``; the
last line of the output is a JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from playwright.sync_api import Page, sync_playwright

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))  # testbed/ is the repository's, not installed

from testbed.servers import free_ports  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
TARGET_INPUT_P95_MS = 50.0
TARGET_ESTOP_P95_MS = 100.0
TARGET_READY_MS = 1000.0
SAFETY = {"max_stall_s": 0.25, "feedback_timeout_s": 0.25}
TRACK_INPUT = """() => {
  window.__delays = [];
  const note = (ev) => window.__delays.push(performance.now() - ev.timeStamp);
  window.addEventListener("pointerdown", note, { capture: true });
  window.addEventListener("keydown", note, { capture: true });
}"""


@contextlib.contextmanager
def server(folder: Path) -> Iterator[httpx.Client]:
    """``orthosis serve`` on free loopback ports; a client on it."""
    port, viser_port = free_ports(2)
    exe = Path(sys.executable).with_name("orthosis")
    cmd = [str(exe), "serve", "--port", str(port), "--viser-port", str(viser_port), "--db", str(folder / "b.sqlite3")]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with (folder / "server.log").open("wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10.0)
    try:
        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if http.get("/api/health").status_code == 200:
                    break
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError((folder / "server.log").read_text())
            time.sleep(0.1)
        yield http
    finally:
        http.close()
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


@contextlib.contextmanager
def cpu_hogs(n: int) -> Iterator[None]:
    """``n`` CPU-bound processes, ended (by their pid) afterwards."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def wait_state(http: httpx.Client, states: tuple[str, ...], timeout_s: float = 30.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = http.get("/api/status").json()
        if status["state"] in states:
            return status
        if time.monotonic() > deadline:
            raise RuntimeError(f"state stayed {status['state']}")
        time.sleep(0.05)


def start_session(http: httpx.Client, subject_id: int) -> int:
    wait_state(http, ("idle", "faulted", "estopped"))
    body = {"subject_id": subject_id, "trajectory": {"kind": "sine", "duration_s": 60}, "safety": SAFETY}
    r = http.post("/api/sessions", json=body)
    r.raise_for_status()
    wait_state(http, ("running",))
    return int(r.json()["id"])


def input_delays(page: Page, n: int) -> list[float]:
    page.evaluate(TRACK_INPUT)
    target = page.locator("#live-h")
    for i in range(n):
        if i % 2:
            target.click()
        else:
            page.keyboard.press("Shift")  # a key that changes nothing on the page
        page.wait_for_timeout(60)
    return [float(x) for x in page.evaluate("() => window.__delays")]


def estop_latencies(page: Page, http: httpx.Client, subject_id: int, presses: int) -> tuple[list[float], list[int]]:
    latencies: list[float] = []
    missed: list[int] = []
    for _ in range(presses):
        sid = start_session(http, subject_id)
        page.wait_for_timeout(1500)
        before = page.evaluate("() => performance.getEntriesByName('estop').length")
        page.keyboard.press("Escape")
        page.wait_for_function(f"() => performance.getEntriesByName('estop').length > {before}", timeout=10_000)
        latencies.append(float(page.evaluate("() => performance.getEntriesByName('estop').at(-1).duration")))
        wait_state(http, ("estopped", "idle", "faulted"))
        session = http.get(f"/api/sessions/{sid}").json()
        if session["status"] != "estopped":
            raise RuntimeError(f"session {sid} ended {session['status']}: {session['reason']}")
        missed.append(int(session["summary"]["timing"].get("missed_ticks", 0)))
    return latencies, missed


READY_OBSERVER = """new MutationObserver((_, obs) => {
     if (document.documentElement?.dataset.ready) { window.__readyAt = performance.now(); obs.disconnect(); }
   }).observe(document, {attributes: true, subtree: true, attributeFilter: ["data-ready"]});"""
"""Notes when the page sets ``data-ready`` (navigation to ready is the page's load time)."""


def phase(http: httpx.Client, subject_id: int, *, view: bool, hogs: int, presses: int, inputs: int) -> dict[str, Any]:
    with cpu_hogs(hogs), sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        context = browser.new_context(base_url=str(http.base_url), viewport={"width": 1440, "height": 900})
        page = context.new_page()
        page.add_init_script(f"localStorage.setItem('orthosis_3d_view', '{'on' if view else 'off'}')")
        page.add_init_script(READY_OBSERVER)
        page.goto("/#/run")
        page.wait_for_selector("html[data-ready]", timeout=60_000)
        ready_ms = float(
            page.evaluate("() => (window.__readyAt ?? performance.now())")
            - page.evaluate("() => performance.getEntriesByType('navigation')[0].startTime")
        )
        if view:
            page.wait_for_selector("#viser-frame[data-loaded]", state="attached", timeout=60_000)
        sid = start_session(http, subject_id)
        page.wait_for_timeout(2000)
        delays = input_delays(page, inputs)
        http.post(f"/api/sessions/{sid}/stop")
        latencies, missed = estop_latencies(page, http, subject_id, presses)
        clients = http.get("/api/status").json()["viewer"].get("clients", 0)
        browser.close()
    return {
        "view": view,
        "cpu_hogs": hogs,
        "viewer_clients": clients,
        "ready_ms": round(ready_ms, 1),
        "input_delay_ms": summary(delays),
        "estop_ms": summary(latencies),
        "missed_ticks_per_session": missed,
    }


def summary(values: list[float]) -> dict[str, float | int]:
    a = np.asarray(values, dtype=float)
    if not len(a):
        return {"n": 0}
    return {
        "n": len(a),
        "p50": round(float(np.percentile(a, 50)), 1),
        "p95": round(float(np.percentile(a, 95)), 1),
        "max": round(float(a.max()), 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presses", type=int, default=10, help="E-STOP presses per phase (one session each)")
    parser.add_argument("--inputs", type=int, default=80, help="clicks and keys per phase")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, server(Path(tmp)) as http:
        r = http.post("/api/subjects", json={"code": "BENCH", "body_mass_kg": 70, "height_m": 1.75})
        r.raise_for_status()
        subject_id = int(r.json()["id"])
        common = {"presses": args.presses, "inputs": args.inputs}
        baseline = phase(http, subject_id, view=False, hogs=0, **common)
        loaded = phase(http, subject_id, view=True, hogs=2, **common)
    for name, res in (("baseline", baseline), ("loaded", loaded)):
        d, e = res["input_delay_ms"], res["estop_ms"]
        print(
            f"{name:9} 3D view {'on ' if res['view'] else 'off'} hogs {res['cpu_hogs']}: ready {res['ready_ms']} ms; "
            f"input delay p50 {d['p50']} "
            f"p95 {d['p95']} max {d['max']} ms (n={d['n']}); E-STOP p50 {e['p50']} p95 {e['p95']} max {e['max']} ms "
            f"(n={e['n']}); missed ticks per session {res['missed_ticks_per_session']}"
        )
    met = (
        loaded["input_delay_ms"]["p95"] < TARGET_INPUT_P95_MS
        and loaded["estop_ms"]["p95"] < TARGET_ESTOP_P95_MS
        and baseline["ready_ms"] < TARGET_READY_MS
    )
    out = {
        "baseline": baseline,
        "loaded": loaded,
        "targets_ms": {
            "input_delay_p95": TARGET_INPUT_P95_MS,
            "estop_p95": TARGET_ESTOP_P95_MS,
            "ready_on_a_calm_machine": TARGET_READY_MS,
        },
        "targets_met": met,
    }
    print(json.dumps(out))
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
