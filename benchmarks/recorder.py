"""Benchmark of the session recorder: a 10-minute 1 kHz session as fast as possible.

A producer thread generates 600 000 realistic samples (:mod:`testbed.synthetic`: a
sine tracked with a lag, quantised encoder noise, a noisy torque, slowly adapting
gains, gain-limit episodes) and puts them into a bounded queue; the real
:class:`sessions.Recorder` drains it into a real SQLite file. Then the two plot
queries are timed on a fresh reader.

Printed: samples per second (targets: >= 20 000, i.e. 20x real time), CPU time per
sample (whole process, and with the producer's own CPU time taken out), database bytes
per minute of session (target < 3 MB), time to fetch a 2000-point plot (target
< 50 ms) and a 10 s full-resolution window. A second pass (1 minute by default)
records with the real-time pattern (a drain every 20 samples, a commit every ~100,
the open chunk growing in place) at 10x real time, to give the CPU cost and the file
size of a session recorded live. The last line is one JSON object.

Figures measured on the development container (2 shared cores, Python 3.11, SQLite
3.40; ranges over several runs while other work was running):

=======================================  =====================  ==========
figure                                   measured               target
=======================================  =====================  ==========
samples per second, as fast as possible  100 000 - 195 000      >= 20 000
CPU per sample, recorder only            2.7 - 3.7 us
CPU per sample, real-time pattern        5.7 - 12 us (~1 %)
bytes per minute of session              1.32 MB (22 B/sample)  < 3 MB
bytes per minute, real-time pattern      1.39 MB                < 3 MB
2000-point plot, median                  1 - 7 ms               < 50 ms
2000-point plot, first call (cold)       17 - 31 ms             < 50 ms
10 s full-resolution window              3 - 6 ms
longest batch commit (WAL checkpoint)    10 - 80 ms
=======================================  =====================  ==========

Why this layout: chunks of contiguous ticks whose columns are float32, byte-shuffled
and zlib-compressed (``sessions.storage.layout``: 19 B per sample of data, against 116 B per
sample and 7 MB per minute for one row per tick); the last chunk grows in place at
real-time pace (``sessions.storage.assembler``: without it 100-sample rows made the file
2.4 MB per minute); and a per-chunk min/max overview (``sessions.storage.overview``) so that a
plot reads ~1/100 of the data instead of decoding all of it (~70 ms for 10 minutes).

Usage: ``python benchmarks/recorder.py [--minutes 10] [--paced-minutes 1] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import queue
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from control_core.contract import Event, EventKind  # noqa: E402
from sessions import Recorder, SessionReader, SessionStore  # noqa: E402
from testbed.synthetic import sample_block  # noqa: E402

RATE_HZ = 1000
PERIOD_S = 1.0 / RATE_HZ
BLOCK = 10_000


def _produce(samples: queue.Queue[Any], events: queue.Queue[Any], n_samples: int, pace: float | None) -> float:
    """Put a session's START, ``n_samples`` synthetic samples and END; returns the thread's CPU time (s)."""
    rng = np.random.default_rng(1)
    started = time.thread_time()
    events.put(Event(EventKind.START, 0, 0.0, "benchmark"))
    began = time.perf_counter()
    for start in range(0, n_samples, BLOCK):
        for sample in sample_block(start, min(BLOCK, n_samples - start), PERIOD_S, rng):
            if pace is not None:
                while (time.perf_counter() - began) * pace * RATE_HZ < sample[0]:
                    time.sleep(0.0005)
            samples.put(sample)
    last = n_samples - 1
    end = {"status": "completed", "reason": "benchmark", "timing": {}}
    events.put(Event(EventKind.END, last, last * PERIOD_S, "benchmark", end))
    return time.thread_time() - started


def record(
    db: Path,
    n_samples: int,
    *,
    pace: float | None = None,
    flush_interval_s: float = 0.1,
    poll_interval_s: float = 0.02,
) -> dict[str, Any]:
    """Record ``n_samples`` through a real Recorder; returns timings and sizes.

    Args:
        db: Database file to create.
        n_samples: Session length.
        pace: None: as fast as possible; else this many times real time.
        flush_interval_s: The recorder's commit interval.
        poll_interval_s: The recorder's sleep between drains.
    """
    store = SessionStore(db)
    session_id = store.create_session(
        None, {"benchmark": True}, controller="APSMC", trajectory_kind="sine", backend="bench"
    )
    samples: queue.Queue[Any] = queue.Queue(maxsize=50_000)
    events: queue.Queue[Any] = queue.Queue()
    recorder = Recorder(
        store, session_id, samples, events, flush_interval_s=flush_interval_s, poll_interval_s=poll_interval_s
    )
    producer_cpu_s = [0.0]

    def produce() -> None:
        producer_cpu_s[0] = _produce(samples, events, n_samples, pace)

    cpu0, wall0 = time.process_time(), time.perf_counter()
    recorder.start()
    producer = threading.Thread(target=produce)
    producer.start()
    producer.join()
    if not recorder.join(600):
        raise RuntimeError("recorder did not finish")
    wall_s = time.perf_counter() - wall0
    cpu_s = time.process_time() - cpu0
    if recorder.failed.is_set():
        raise RuntimeError(recorder.error)
    store.pragma("wal_checkpoint", "TRUNCATE")
    info = store.queries.get_session(session_id)
    store.close()
    minutes = n_samples * PERIOD_S / 60.0
    wal = db.with_name(db.name + "-wal")
    size = db.stat().st_size + (wal.stat().st_size if wal.exists() else 0)
    return {
        "session_id": session_id,
        "wall_s": wall_s,
        "samples_per_s": n_samples / wall_s,
        "cpu_us_per_sample": 1e6 * cpu_s / n_samples,
        "recorder_cpu_us_per_sample": 1e6 * (cpu_s - producer_cpu_s[0]) / n_samples,
        "db_bytes": size,
        "db_bytes_per_minute": size / minutes,
        "n_samples": info.summary.n_samples,
        "commits": recorder.stats.commits,
        "max_commit_ms": 1e3 * recorder.stats.max_commit_s,
    }


def time_queries(db: Path, session_id: int, duration_s: float) -> dict[str, float]:
    """Median (and first) time of a 2000-point plot and a 10 s window."""
    with SessionReader(db) as reader:
        plot_ms, window_ms = [], []
        for i in range(7):
            t0 = time.perf_counter()
            plot = reader.get_samples_decimated(session_id, points=2000)
            plot_ms.append(1e3 * (time.perf_counter() - t0))
            start = (duration_s - 10.0) * i / 7
            t0 = time.perf_counter()
            window = reader.get_samples_window(session_id, start, start + 10.0)
            window_ms.append(1e3 * (time.perf_counter() - t0))
        assert len(plot) <= 2000 and len(window) >= 10_000, (len(plot), len(window))
    return {
        "plot_2000_ms": statistics.median(plot_ms),
        "plot_2000_first_ms": plot_ms[0],
        "window_10s_ms": statistics.median(window_ms),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the figures and a final JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--paced-minutes", type=float, default=1.0)
    parser.add_argument("--keep", type=Path, default=None, help="keep the databases here")
    args = parser.parse_args(argv)
    n = int(args.minutes * 60 * RATE_HZ)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        fast = record(folder / "bench-fast.sqlite3", n)
        queries = time_queries(folder / "bench-fast.sqlite3", fast["session_id"], n * PERIOD_S)
        # The real-time pattern (a drain per 20 samples, a commit per ~100), 10x faster.
        paced_n = int(args.paced_minutes * 60 * RATE_HZ)
        paced = record(folder / "bench-paced.sqlite3", paced_n, pace=10.0, flush_interval_s=0.01, poll_interval_s=0.002)
    result = {
        "samples": n,
        "samples_per_s": round(fast["samples_per_s"]),
        "realtime_factor": round(fast["samples_per_s"] / RATE_HZ, 1),
        "cpu_us_per_sample": round(fast["cpu_us_per_sample"], 2),
        "recorder_cpu_us_per_sample": round(fast["recorder_cpu_us_per_sample"], 2),
        "db_bytes_per_minute": round(fast["db_bytes_per_minute"]),
        "db_bytes_per_sample": round(fast["db_bytes"] / n, 2),
        "db_bytes_per_minute_paced": round(paced["db_bytes_per_minute"]),
        "recorder_cpu_us_per_sample_paced": round(paced["recorder_cpu_us_per_sample"], 2),
        "max_commit_ms": round(fast["max_commit_ms"], 2),
        "plot_2000_ms": round(queries["plot_2000_ms"], 2),
        "plot_2000_first_ms": round(queries["plot_2000_first_ms"], 2),
        "window_10s_ms": round(queries["window_10s_ms"], 2),
    }
    targets = {
        "samples_per_s": result["samples_per_s"] >= 20 * RATE_HZ,
        "db_bytes_per_minute": result["db_bytes_per_minute"] < 3e6,
        "db_bytes_per_minute_paced": result["db_bytes_per_minute_paced"] < 3e6,
        "plot_2000_ms": result["plot_2000_ms"] < 50,
    }
    for key, value in result.items():
        mark = "" if key not in targets else ("  ok" if targets[key] else "  MISSED TARGET")
        print(f"{key:32s} {value}{mark}")
    result["targets_met"] = all(targets.values())
    print(json.dumps(result))
    return 0 if result["targets_met"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
