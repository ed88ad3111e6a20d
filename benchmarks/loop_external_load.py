"""The control loop through the real server beside other programs, and the machine's own reference.

A bedside computer runs other programs beside the session. For each load below (all of
them processes of their own, never threads of the server), this benchmark runs:

- the **bare loop**: a single-threaded Python loop in a process of its own at SCHED_FIFO
  50 (sleep, then spin to an absolute deadline: the control loop's pacer, no work), for
  ``--seconds``: what the machine allows a Python loop under that load;
- with ``--bare-beside``, the bare loop also beside each session (the same minutes, the
  same stalls of the host), and each session's worst lateness over it;
- ``--sessions`` sessions of ``--seconds`` through ``orthosis serve --backend sim`` with
  the **default** safety limits (a stall the leg does not allow ends the session), one
  after the other, each read back from the record: its outcome, worst lateness, worst
  missed streak, ridden stalls.

Loads (``--loads``):

- ``cpu2``, ``cpu6``: 2 or 6 CPU-bound programs at normal priority;
- ``mixed``: 6 CPU-bound programs, two programs that keep starting short Python
  processes, one that writes and fsyncs 32 MiB files (an update beside the session);
- ``chromium``: Debian's chromium (headless, software WebGL) drawing the therapist's
  page with the 3D view on, during the sessions and the bare loop alike.

With ``--trace DIR``, the first session of each load runs under ``perf sched record``
(Debian's ``linux-perf``; needs root) and each time the loop thread was off its CPU for
more than 1.5 ms (a tick at least half a period late) is put down to one cause:

- ``own_process``: another thread of the control process woke it: the loop had waited for
  something that thread held (the interpreter lock, a lock), and the load had taken that
  thread's CPU;
- ``hypervisor``: for most of the excess, the guest CPU ran nothing at all (every task on
  it was accounted less run time than the wall clock gave: the host took the virtual
  CPU away, which no program in the guest can prevent);
- ``other``: neither.

Everything talks to loopback only and ends by itself. Prints one line per load and, as
the last line, a JSON object with every session's figures and, per load, the faulted
count, the worst lateness, the worst streak and the ratio of the product's worst lateness
to the bare loop's. Targets on a 2-core machine: no faulted session, worst lateness
within 3x of the bare loop's, worst missed streak at most 3.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # testbed/ is the repository's, not installed

from testbed.servers import clean_env, free_ports, wait_until_healthy  # noqa: E402

CHROMIUM = "/usr/bin/chromium"

BARE_LOOP = """
import json, os, sys, time
seconds = float(sys.argv[1])
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    fifo = True
except OSError:
    fifo = False
period = 0.001
clock = time.monotonic
start = clock()
deadline = start
worst = 0.0
streak = 0
ticks = 0
while deadline - start < seconds:
    remaining = deadline - clock() - 0.0002
    if remaining > 0:
        time.sleep(remaining)
    now = clock()
    while now < deadline:
        now = clock()
    late = now - deadline
    missed = int(late // period)
    worst = max(worst, late)
    streak = max(streak, missed)
    deadline += (missed + 1) * period
    ticks += 1
print(json.dumps({"lateness_max_ms": 1000 * worst, "worst_missed_streak": streak, "ticks": ticks, "fifo": fifo}))
"""

STARTER = "import subprocess, sys\nwhile True:\n    subprocess.run([sys.executable, '-c', 'import json, decimal'])\n"

WRITER = """
import os, sys
path = sys.argv[1]
block = os.urandom(1 << 20)
while True:
    with open(path, "wb") as f:
        for _ in range(32):
            f.write(block)
        f.flush()
        os.fsync(f.fileno())
    os.unlink(path)
"""


@contextlib.contextmanager
def server(folder: Path) -> Iterator[httpx.Client]:
    """``orthosis serve --backend sim`` on free loopback ports; a client on it."""
    port, viser_port = free_ports(2)
    exe = Path(sys.executable).with_name("orthosis")
    cmd = [str(exe), "serve", "--port", str(port), "--viser-port", str(viser_port), "--estop-port", "0"]
    cmd += ["--db", str(folder / "b.sqlite3"), "--backend", "sim"]
    with (folder / "server.log").open("wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=clean_env(), start_new_session=True)
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)
    try:
        wait_until_healthy(proc, str(http.base_url).rstrip("/"), timeout_s=60.0)
        yield http
    finally:
        http.close()
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


@contextlib.contextmanager
def external_load(kind: str, folder: Path, base_url: str) -> Iterator[None]:
    """The programs of load ``kind``, ended afterwards."""
    procs: list[subprocess.Popen[bytes]] = []
    browser: Any = None
    playwright: Any = None
    hogs = {"cpu2": 2, "cpu6": 6, "mixed": 6}.get(kind, 0)
    try:
        procs += [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(hogs)]
        if kind == "mixed":
            procs += [subprocess.Popen([sys.executable, "-c", STARTER]) for _ in range(2)]
            procs.append(subprocess.Popen([sys.executable, "-c", WRITER, str(folder / "update.bin")]))
        if kind == "chromium":
            from playwright.sync_api import sync_playwright

            playwright = sync_playwright().start()
            args = ["--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
            browser = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)
            page = browser.new_page(base_url=base_url, viewport={"width": 1440, "height": 900})
            page.add_init_script("localStorage.setItem('orthosis_3d_view', 'on')")
            page.goto("/#/run")
        time.sleep(1.0)
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()
        if browser is not None:
            browser.close()
        if playwright is not None:
            playwright.stop()


def bare_loop(seconds: float) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, "-c", BARE_LOOP, str(seconds)], capture_output=True, text=True, timeout=seconds + 60
    )
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def bare_loop_beside(seconds: float) -> subprocess.Popen[str]:
    """The bare loop started now, for ``seconds`` (read with :func:`bare_result`)."""
    return subprocess.Popen([sys.executable, "-c", BARE_LOOP, str(seconds)], stdout=subprocess.PIPE, text=True)


def bare_result(proc: subprocess.Popen[str], timeout_s: float) -> dict[str, Any]:
    result: dict[str, Any] = json.loads(proc.communicate(timeout=timeout_s)[0].strip().splitlines()[-1])
    return result


def one_session(http: httpx.Client, subject_id: int, seconds: float) -> dict[str, Any]:
    body = {"subject_id": subject_id, "trajectory": {"kind": "sine", "duration_s": seconds}}
    r = http.post("/api/sessions", json=body)
    r.raise_for_status()
    sid = int(r.json()["id"])
    deadline = time.monotonic() + seconds + 60
    while True:
        info = http.get(f"/api/sessions/{sid}").json()
        if info["status"] not in ("running", "stopping", "starting"):
            break
        if time.monotonic() > deadline:
            raise RuntimeError(f"session {sid} did not end")
        time.sleep(0.25)
    while http.get("/api/status").json()["state"] in ("running", "stopping"):
        time.sleep(0.1)
    timing = info["summary"]["timing"]
    end = [e for e in http.get(f"/api/sessions/{sid}/events").json() if e["kind"] == "end"]
    data = end[-1]["data"] if end else {}
    return {
        "id": sid,
        "status": info["status"],
        "reason": info["reason"],
        "lateness_max_ms": round(float(timing.get("lateness_max_us", 0.0)) / 1000, 2),
        "worst_missed_streak": int(timing.get("worst_missed_streak", 0)),
        "stalls_ridden": data.get("stalls_ridden"),
        "worst_stall_ms": data.get("worst_stall_ms"),
    }


OFF_CPU_LATE_S = 0.0015
"""A loop-thread absence counted as a stall by ``--trace``: a tick at least half a period late."""

SCHED_LINE = re.compile(r"^\s*(\d+)/(\d+)\s+\[(\d+)\]\s+([\d.]+):\s+(\S+):\s+(.*)$")
SWITCH = re.compile(r"prev_pid=(\d+) prev_prio=(\d+) prev_state=(\S+) ==> .*next_pid=(\d+) next_prio=(\d+)")
WAKING = re.compile(r"pid=(\d+) prio=(\d+)")
RUNTIME = re.compile(r"pid=(\d+) runtime=(\d+)")
LOOP_KERNEL_PRIO = 49
"""The kernel's prio for SCHED_FIFO 50, the loop thread's priority."""


def stolen_s() -> float:
    """CPU time the host has taken from this virtual machine's CPUs since boot (``steal`` in /proc/stat)."""
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


def record_sched(path: Path, seconds: float) -> subprocess.Popen[bytes]:
    """``perf sched record`` of the whole machine for ``seconds``, into ``path``."""
    cmd = ["perf", "sched", "record", "-a", "-o", str(path), "--", "sleep", f"{seconds:.1f}"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def classify_stalls(perf_data: Path) -> dict[str, Any]:
    """The loop thread's absences over ``OFF_CPU_LATE_S`` in a ``perf sched`` recording, by cause."""
    text = subprocess.run(
        ["perf", "script", "-i", str(perf_data), "-F", "pid,tid,cpu,time,event,trace"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    events = []
    for line in text.splitlines():
        m = SCHED_LINE.match(line)
        if m:
            events.append((int(m[1]), int(m[2]), int(m[3]), float(m[4]), m[5], m[6]))
    # The loop thread: SCHED_FIFO 50, not a process's first thread (the kernel's watchdogs are).
    loop_tid = pid = -1
    for ev_pid, tid, _, _, kind, rest in events:
        s = SWITCH.search(rest) if kind == "sched:sched_switch" else None
        if s and int(s[2]) == LOOP_KERNEL_PRIO and int(s[1]) == tid and tid != ev_pid:
            loop_tid, pid = tid, ev_pid
            break
    if loop_tid < 0:
        raise RuntimeError(f"no SCHED_FIFO 50 loop thread in {perf_data}")
    # Each absence: the run time the kernel accounted to any task on the loop's CPU in it.
    off: tuple[float, int] | None = None
    waker: int | None = None
    accounted_s = 0.0
    counts = {"own_process": 0, "hypervisor": 0, "other": 0}
    worst: dict[str, float] = dict.fromkeys(counts, 0.0)
    for ev_pid, tid, cpu, t, kind, rest in events:
        if kind == "sched:sched_stat_runtime":
            r = RUNTIME.search(rest)
            if r and off is not None and cpu == off[1]:
                accounted_s += int(r[2]) * 1e-9
        elif kind == "sched:sched_waking":
            w = WAKING.search(rest)
            if w and int(w[1]) == loop_tid:
                waker = tid if ev_pid == pid else None
        elif kind == "sched:sched_switch" and (s := SWITCH.search(rest)):
            if int(s[1]) == loop_tid:
                off, waker, accounted_s = (t, cpu), None, 0.0
            elif int(s[4]) == loop_tid and off is not None:
                gap = t - off[0]
                if gap > OFF_CPU_LATE_S:
                    if waker is not None:
                        cause = "own_process"
                    elif gap - accounted_s >= 0.5 * (gap - 0.001):
                        cause = "hypervisor"
                    else:
                        cause = "other"
                    counts[cause] += 1
                    worst[cause] = max(worst[cause], round(1000 * gap, 2))
                off = None
    span = events[-1][3] - events[0][3] if events else 0.0
    return {
        "traced_s": round(span, 1),
        "absences_over_ms": 1000 * OFF_CPU_LATE_S,
        "by_cause": counts,
        "worst_ms_by_cause": worst,
    }


def beside_summary(sessions: list[dict[str, Any]]) -> dict[str, Any]:
    """Each session's worst lateness over that of the bare loop that ran beside it."""
    bare = [s["bare_beside"] for s in sessions]
    ratios = sorted(
        s["lateness_max_ms"] / s["bare_beside"]["lateness_max_ms"]
        for s in sessions
        if s["bare_beside"]["lateness_max_ms"] > 0
    )
    return {
        "bare_beside_worst_ms": round(max(b["lateness_max_ms"] for b in bare), 2),
        "bare_beside_worst_streak": max(b["worst_missed_streak"] for b in bare),
        "ratio_beside_median": round(ratios[len(ratios) // 2], 2) if ratios else None,
        "ratio_beside_worst": round(ratios[-1], 2) if ratios else None,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loads", default="cpu2,cpu6,mixed,chromium", help="comma-separated (see the docstring)")
    parser.add_argument("--sessions", type=int, default=20, help="sessions per load (default 20)")
    parser.add_argument("--seconds", type=float, default=30.0, help="length of each session (default 30 s)")
    parser.add_argument("--trace", type=Path, help="trace each load's first session with perf sched into this folder")
    parser.add_argument("--bare-beside", action="store_true", help="run the bare loop beside every session too")
    opts = parser.parse_args()
    if opts.trace is not None and shutil.which("perf") is None:
        parser.error("--trace: perf not found (Debian's linux-perf: apt-get install linux-perf)")
    loads = [k.strip() for k in opts.loads.split(",") if k.strip()]
    unknown = sorted(set(loads) - {"cpu2", "cpu6", "mixed", "chromium"})
    if unknown:
        parser.error(f"--loads: unknown load {unknown[0]!r}")
    results: dict[str, Any] = {"sessions_per_load": opts.sessions, "session_s": opts.seconds, "loads": {}}
    with tempfile.TemporaryDirectory() as tmp, server(Path(tmp)) as http:
        created = http.post("/api/subjects", json={"code": "LOAD1", "body_mass_kg": 70, "height_m": 1.75})
        created.raise_for_status()
        subject = created.json()
        for kind in loads:
            with external_load(kind, Path(tmp), str(http.base_url)):
                stolen = stolen_s()
                bare = bare_loop(opts.seconds)
                bare["cpu_stolen_s"] = round(stolen_s() - stolen, 2)
                sessions = []
                for n in range(opts.sessions):
                    recording = None
                    if opts.trace is not None and n == 0:
                        opts.trace.mkdir(parents=True, exist_ok=True)
                        recording = record_sched(opts.trace / f"{kind}.perf.data", opts.seconds)
                        time.sleep(0.5)
                    stolen = stolen_s()
                    beside = bare_loop_beside(opts.seconds + 1.0) if opts.bare_beside else None
                    sessions.append(one_session(http, subject["id"], opts.seconds))
                    sessions[-1]["cpu_stolen_s"] = round(stolen_s() - stolen, 2)
                    if beside is not None:
                        sessions[-1]["bare_beside"] = bare_result(beside, opts.seconds + 60)
                    if recording is not None:
                        recording.wait(timeout=60)
                        sessions[-1]["trace"] = classify_stalls(opts.trace / f"{kind}.perf.data")
            worst = max(s["lateness_max_ms"] for s in sessions)
            faulted = [s for s in sessions if s["status"] != "completed"]
            summary = {
                "bare": bare,
                "sessions": sessions,
                "faulted": len(faulted),
                "worst_lateness_ms": worst,
                "worst_missed_streak": max(s["worst_missed_streak"] for s in sessions),
                "ratio_to_bare": round(worst / bare["lateness_max_ms"], 2) if bare["lateness_max_ms"] > 0 else None,
            }
            if opts.bare_beside:
                summary.update(beside_summary(sessions))
            results["loads"][kind] = summary
            print(
                f"{kind:8} bare {bare['lateness_max_ms']:.2f} ms (streak {bare['worst_missed_streak']}); "
                f"sessions: {len(faulted)}/{len(sessions)} faulted, worst {worst:.2f} ms "
                f"(x{summary['ratio_to_bare']}), streak {summary['worst_missed_streak']}",
                flush=True,
            )
            for s in faulted:
                print(f"         session {s['id']} {s['status']}: {s['reason']}", flush=True)
            if opts.bare_beside:
                print(
                    f"         bare loop beside the sessions: worst {summary['bare_beside_worst_ms']:.2f} ms "
                    f"(streak {summary['bare_beside_worst_streak']}); session over its bare loop: "
                    f"median x{summary['ratio_beside_median']}, worst x{summary['ratio_beside_worst']}",
                    flush=True,
                )
            if "trace" in sessions[0]:
                t = sessions[0]["trace"]
                print(
                    f"         traced session: absences over 1.5 ms by cause {t['by_cause']}, "
                    f"worst ms {t['worst_ms_by_cause']}",
                    flush=True,
                )
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
