"""Benchmark of the clinic database: devices uploading, then the station's history queries.

Builds ``--devices`` device databases (10 by default), each with ``--sessions``
recorded sessions (100) of ``--minutes`` (10) of the project's synthetic recorder data
(:func:`testbed.synthetic.synthetic_block`, written through the store as a batch
run writes it), on 10 patients shared by every device (created on the first device,
pulled by the others), so one patient has ``devices * sessions / 10`` sessions from
every device. A throwaway PostgreSQL cluster (Debian's binaries, fsync on) is started
unless ``--url`` names a database.

Then:

1. **upload**: each device's uploader empties its outbox alone (one link at a time);
   throughput is recorded session time over upload wall time (target >= 50x real time
   per device link, on loopback);
2. **station**: a real station server (``orthosis serve --store postgresql://...`` in a
   process of its own, on 127.0.0.1) answers the history list (``GET /api/sessions``, target p99 < 50 ms),
   one patient's progress over all their sessions (``GET /api/subjects/{id}/progress``,
   < 200 ms) and a 2000-point plot of a random session (``GET .../samples?points=2000``,
   < 50 ms); the same requests to a device's own server (its SQLite) are the baseline
   measured in the same run;
3. **convergence**: every device, its clock set up to 10 minutes off, makes ``--edits``
   (20) offline edits of the shared patients, two create the same new code, then all
   reconnect at once: the time until every copy equals the clinic's (the conflict merged
   as soon as it is listed), the fields that still differ (target 0) and the acknowledged
   edits missing from the clinic's history (target 0).

``--scale`` multiplies the number of sessions per device (0.1: 10 per device, 100 in all)
for a routine run; the full size is ``--scale 1``. The last line printed is one JSON object.

Usage: ``python benchmarks/clinic.py [--scale 1] [--devices 10] [--sessions 100] [--minutes 10]
[--requests 200] [--edits 20] [--url postgresql://...] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import random
import shutil
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, closing, contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from control_core.contract import Event, EventKind  # noqa: E402
from sessions import SessionStore  # noqa: E402
from sessions.clinic.uploader import ClinicUploader  # noqa: E402
from testbed.clinic_sync import SkewedClock, divergent_fields, patient_copy  # noqa: E402
from testbed.postgres import running_cluster  # noqa: E402
from testbed.servers import clean_env, free_port, wait_until_healthy  # noqa: E402
from testbed.synthetic import synthetic_block  # noqa: E402

PATIENTS = 10
RATE_HZ = 1000
TARGETS = {
    "upload_x_realtime": 50.0,
    "history_p99_ms": 50.0,
    "progress_p99_ms": 200.0,
    "plot_p99_ms": 50.0,
    "divergent_fields": 0,
    "edits_missing_in_clinic": 0,
}


def record_device(args: tuple[Path, int, int, int]) -> float:
    """Record one device's sessions (in a process of its own); seconds it took."""
    path, device_index, n_sessions, n_samples = args
    began = time.perf_counter()
    start = datetime(2026, 1, 5, 8, 0, tzinfo=UTC) + timedelta(minutes=device_index)
    with SessionStore(path) as store:
        patients = store.queries.list_subjects()
        rng = np.random.default_rng(device_index)
        for i in range(n_sessions):
            at = start + timedelta(hours=12 * i)
            subject = patients[i % len(patients)]
            session_id = store.create_session(subject.id, {"bench": True}, controller="APSMC", started_at=at)
            block = synthetic_block(0, n_samples, 1.0 / RATE_HZ, rng)
            store.append_samples(session_id, block)  # type: ignore[arg-type]
            store.append_events(session_id, [Event(EventKind.START, 0, 0.0, "bench")])
            end = at + timedelta(seconds=n_samples / RATE_HZ)
            store.finish_session(session_id, "completed", "bench", ended_at=end)
    return time.perf_counter() - began


def prepare_devices(folder: Path, url: str, devices: int, sessions: int, n_samples: int) -> list[Path]:
    """Device databases sharing the patients of the first one, then their sessions recorded."""
    paths = [folder / f"device-{d:02d}.sqlite3" for d in range(devices)]
    with SessionStore(paths[0]) as first:
        for p in range(PATIENTS):
            first.create_subject(f"PAT-{p:02d}", body_mass_kg=60.0 + p, height_m=1.6 + p / 100)
        assert ClinicUploader(first, url).run_round()
    for path in paths[1:]:
        with SessionStore(path) as store:
            assert ClinicUploader(store, url).run_round()  # pulls the patients
    jobs = [(path, d, sessions, n_samples) for d, path in enumerate(paths)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(record_device, jobs)
    return paths


def upload_all(paths: list[Path], url: str, session_s: float) -> list[dict[str, Any]]:
    """Each device uploads alone; per device: sessions, bytes, seconds, times real time."""
    results = []
    for path in paths:
        with SessionStore(path) as store:
            uploader = ClinicUploader(store, url)
            with store.reader() as reader:
                n = reader.outbox_counts().get("session", 0)
            began = time.perf_counter()
            ok = uploader.run_round()
            elapsed = time.perf_counter() - began
            assert ok, uploader.status.last_error
            results.append(
                {
                    "device": path.stem,
                    "sessions": n,
                    "db_mb": round(path.stat().st_size / 1e6, 1),
                    "seconds": round(elapsed, 2),
                    "x_realtime": round(n * session_s / elapsed, 1),
                }
            )
            print(f"  {path.stem}: {n} sessions in {elapsed:.1f} s = {n * session_s / elapsed:.0f}x real time")
    return results


def converge_after_offline_edits(
    paths: list[Path], url: str, edits_per_device: int, rng: random.Random
) -> dict[str, Any]:
    """Offline edits on every device, then all reconnect at once; how long until every copy is the clinic's.

    Each device's clock is set up to 10 minutes off, and it edits the shared patients'
    mass, height and notes ``edits_per_device`` times while offline; the first two devices
    also create the same new patient code (a conflict, merged as a person would as soon as
    it is listed). Then every uploader runs its rounds at once, a thread each as in the
    devices' servers, until nothing is pending and no field of any patient differs.
    """
    from sessions.clinic.connection import connect
    from sessions.clinic.reader import ClinicReader
    from sessions.clinic.station import clinic_conflicts, resolve_clinic_conflict

    clocks = [SkewedClock(timedelta(seconds=rng.uniform(-600, 600))) for _ in paths]
    stores = [SessionStore(path, clock=clock) for path, clock in zip(paths, clocks, strict=True)]
    try:
        uploaders = [ClinicUploader(store, url) for store in stores]
        for store in stores:
            patients = store.queries.list_subjects()
            for _ in range(edits_per_device):
                field = rng.choice(["body_mass_kg", "height_m", "notes"])
                value: Any = {"body_mass_kg": rng.uniform(40, 120), "height_m": rng.uniform(1.4, 2.0)}.get(
                    field, f"note {rng.randrange(1000)}"
                )
                store.update_subject(rng.choice(patients).id, **{field: value})
        for index, store in enumerate(stores[:2]):
            store.create_subject("NEW-01", body_mass_kg=50.0 + 40 * index, height_m=1.6 + 0.3 * index)
        began, rounds, merged = time.perf_counter(), 0, 0
        with ThreadPoolExecutor(len(uploaders)) as pool:
            while True:
                rounds += 1
                assert all(pool.map(lambda u: u.run_round(), uploaders))
                for conflict in clinic_conflicts(url):
                    resolve_clinic_conflict(url, conflict["uuid"], "merge", None)
                    merged += 1
                with ClinicReader(url) as clinic:
                    divergent = divergent_fields([patient_copy(s.queries) for s in stores], patient_copy(clinic))
                pending = sum(sum(s.queries.outbox_counts().values()) for s in stores)
                if (not divergent and not pending) or rounds == 20:
                    break
        converge_s = time.perf_counter() - began
        with connect(url) as pg:
            history = {r[0] for r in pg.execute("SELECT edit_uuid::text FROM subject_history")}
        edits = set()
        for path in paths:
            with closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as local:
                edits |= {r[0] for r in local.execute("SELECT edit_uuid FROM subject_edits")}
    finally:
        for store in stores:
            store.close()
    result = {
        "devices": len(paths),
        "offline_edits": len(paths) * edits_per_device,
        "clock_skew_s_max": round(max(abs(c.skew.total_seconds()) for c in clocks), 1),
        "conflicts_merged": merged,
        "rounds": rounds,
        "converge_s": round(converge_s, 2),
        "divergent_fields": len(divergent),
        "edits_missing_in_clinic": len(edits - history),
    }
    print(
        f"  {result['offline_edits']} offline edits on {len(paths)} devices (clocks up to"
        f" {result['clock_skew_s_max']:.0f} s off): converged in {rounds} rounds, {converge_s:.1f} s;"
        f" {len(divergent)} fields differ, {result['edits_missing_in_clinic']} edits missing"
    )
    return result


@contextmanager
def served(*options: str) -> Iterator[str]:
    """``orthosis serve`` in a process of its own on a free loopback port; its URL."""
    port = free_port()
    command = [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--no-viewer", *options]
    env = clean_env(PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_healthy(proc, url, timeout_s=60)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()


def timed(call: Callable[[], httpx.Response], repeats: int) -> dict[str, float]:
    """p50 / p99 / max in ms of ``repeats`` calls (each must answer 200)."""
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        response = call()
        times.append((time.perf_counter() - began) * 1000)
        assert response.status_code == 200, response.text[:200]
    times.sort()
    return {
        "p50_ms": round(statistics.median(times), 2),
        "p99_ms": round(times[min(len(times) - 1, int(len(times) * 0.99))], 2),
        "max_ms": round(times[-1], 2),
    }


def query_figures(base_url: str, repeats: int, rng: random.Random) -> dict[str, Any]:
    """The three station requests against one server."""
    with httpx.Client(base_url=base_url, timeout=30) as client:
        total = client.get("/api/sessions", params={"limit": 1}).json()["total"]
        ids = [s["id"] for s in client.get("/api/sessions", params={"limit": 1000}).json()["items"]]
        patient = client.get("/api/subjects").json()[0]
        progress_n = len(client.get(f"/api/subjects/{patient['id']}/progress").json()["points"])
        for _ in range(5):  # warm the connections and caches
            client.get("/api/sessions")
        return {
            "sessions": total,
            "progress_sessions": progress_n,
            "history": timed(lambda: client.get("/api/sessions", params={"limit": 50}), repeats),
            "progress": timed(lambda: client.get(f"/api/subjects/{patient['id']}/progress"), repeats),
            "plot": timed(
                lambda: client.get(f"/api/sessions/{rng.choice(ids)}/samples", params={"points": 2000}), repeats
            ),
        }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--devices", type=int, default=10)
    parser.add_argument("--sessions", type=int, default=100, help="sessions per device at --scale 1")
    parser.add_argument("--minutes", type=float, default=10.0, help="length of each session")
    parser.add_argument("--scale", type=float, default=0.1, help="fraction of --sessions recorded (1: full size)")
    parser.add_argument("--requests", type=int, default=200, help="requests per station figure")
    parser.add_argument("--edits", type=int, default=20, help="offline patient edits per device (convergence)")
    parser.add_argument("--url", help="an empty clinic database to use instead of a throwaway cluster")
    parser.add_argument("--keep", type=Path, help="keep the device databases in this folder")
    args = parser.parse_args(argv)
    sessions = max(1, round(args.sessions * args.scale))
    n_samples = int(args.minutes * 60 * RATE_HZ)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="orthosis-clinic-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    rng = random.Random(1)
    with ExitStack() as stack:
        if args.url is None:
            cluster = stack.enter_context(running_cluster(durable=True))
            url = cluster.url(cluster.new_database())
        else:
            url = args.url
        print(f"recording {args.devices} devices x {sessions} sessions of {args.minutes:g} min ...", flush=True)
        began = time.perf_counter()
        paths = prepare_devices(folder, url, args.devices, sessions, n_samples)
        record_s = time.perf_counter() - began
        print(f"recorded in {record_s:.0f} s; uploading one device at a time ...", flush=True)
        uploads = upload_all(paths, url, n_samples / RATE_HZ)
        with ExitStack() as servers:
            station = servers.enter_context(served("--store", url))
            device = servers.enter_context(served("--db", str(paths[0])))
            figures = {"station": query_figures(station, args.requests, rng)}
            figures["device_baseline"] = query_figures(device, args.requests, rng)
        print("offline edits, then every device reconnects at once ...", flush=True)  # the servers are gone
        convergence = converge_after_offline_edits(paths, url, args.edits, rng)
    if args.keep is None:
        shutil.rmtree(folder, ignore_errors=True)
    worst_upload = min(u["x_realtime"] for u in uploads)
    st = figures["station"]
    checks = {
        "upload_x_realtime": worst_upload >= TARGETS["upload_x_realtime"],
        "history_p99_ms": st["history"]["p99_ms"] < TARGETS["history_p99_ms"],
        "progress_p99_ms": st["progress"]["p99_ms"] < TARGETS["progress_p99_ms"],
        "plot_p99_ms": st["plot"]["p99_ms"] < TARGETS["plot_p99_ms"],
        "divergent_fields": convergence["divergent_fields"] == TARGETS["divergent_fields"],
        "edits_missing_in_clinic": convergence["edits_missing_in_clinic"] == TARGETS["edits_missing_in_clinic"],
    }
    for name in ("station", "device_baseline"):
        f = figures[name]
        print(
            f"{name}: {f['sessions']} sessions; history p99 {f['history']['p99_ms']} ms, progress of"
            f" {f['progress_sessions']} sessions p99 {f['progress']['p99_ms']} ms, 2000-point plot p99"
            f" {f['plot']['p99_ms']} ms"
        )
    summary = {
        "devices": args.devices,
        "sessions_per_device": sessions,
        "session_minutes": args.minutes,
        "scale": args.scale,
        "record_s": round(record_s, 1),
        "upload_x_realtime_min": worst_upload,
        "upload_x_realtime_median": statistics.median(u["x_realtime"] for u in uploads),
        "uploads": uploads,
        "convergence": convergence,
        **figures,
        "targets": TARGETS,
        "pass": checks,
        "all_pass": all(checks.values()),
    }
    print(json.dumps(summary))
    return 0 if summary["all_pass"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
