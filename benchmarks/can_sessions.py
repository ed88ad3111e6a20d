"""Sessions on the emulated AK80-9 as on hardware: torque steps at the start and after gaps, the leg at the end.

Runs ``--runs`` sessions (default 20) on the ``can-emulated`` backend (the real CAN
driver, the emulated motor on python-can's virtual bus, the loop at 1 kHz) for subject A:
the leg starts hanging relaxed, the sine fades in, runs ``--seconds``, then the exercise
winds down to the resting posture and the torque is released. Per run:

- ``first_command_delay_ms``: from the motor being enabled to the first command (the
  leg is unattended meanwhile; target at most 2 ms);
- ``start_max_step_nm``: the largest tick-to-tick torque step in the first 200 ms;
- ``steady_rms_step_nm``, ``steady_max_step_nm``: the RMS and the largest tick-to-tick
  step once the fade-in is over (the steady state);
- ``late_max_step_nm``: the largest step within 3 ticks after a gap of over 1.5 ms
  between samples (a late tick or a stale reading), with how many gaps there were;
- ``release_max_speed_rad_s``: the leg's largest speed while the torque is released.

With ``--gap-ms`` each run also has a reply gap injected in the middle of the exercise
(the emulated motor stops answering for that long), to show the held output at work.

``--motor`` says where the emulated motor runs: ``thread`` (in the loop's process, the
backend's default), ``process`` (a process of its own, as the server's sessions run it,
:mod:`control_core.actuators.can.motor_process`), or ``both`` (each placement
``--runs`` times, in turn). ``--load N`` starts N CPU-bound programs (processes, not
threads) beside the runs, the reference included, and ends them afterwards.

``--reference-runs`` sessions on ``sim`` (no gap) give the same figures for the
simulated leg in the same run, as the baseline.

Targets: the start step no larger than the steady state's and never above 1 N m; no
step above 1 N m after a gap (on a loaded machine, for the motor in its own process).
Prints tables and, as the last line, one JSON object (per placement).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from control_core.actuators.registry import create_actuator
from control_core.contract import FIELD_INDEX, SampleFlag
from control_core.controllers import controller_preset
from control_core.plant import resting_angle_rad
from control_core.runtime.config import RunConfig
from control_core.runtime.runner import SessionRunner
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import Sine
from control_core.wind_down import WindDownParams

GAP_S = 0.0015
"""A sample interval longer than this counts as a gap (a late tick or a stale reading)."""


def run_session(backend: str, seconds: float, gap_ms: float, motor_process: bool = False) -> dict[str, Any]:
    """One session on ``backend`` (``motor_process``: the emulated motor in a process of its own); its figures."""
    subject = subject_preset("A")
    plant = subject.plant()
    rest = resting_angle_rad(plant)
    options = {"motor_process": True} if motor_process else {}
    actuator = create_actuator(backend, plant=plant, initial_angle_rad=rest, **options)
    config = RunConfig(
        controller=controller_preset("apsmc"),
        trajectory=Sine(duration_s=seconds),
        safety=SafetyLimits(max_stall_s=0.25, feedback_timeout_s=0.25),
        wind_down=WindDownParams(rest_angle_rad=rest),
    )
    samples: queue.Queue[Any] = queue.Queue(maxsize=200_000)
    runner = SessionRunner(actuator, config, sample_queue=samples)
    runner.start()
    if gap_ms > 0:
        threading.Timer(seconds / 2, _gap, args=(actuator, gap_ms / 1000.0)).start()
    assert runner.join(seconds + 30), "the session did not end"
    rows = np.array(_drain(samples))
    return _figures(rows, runner, actuator)


def _gap(actuator: Any, seconds: float) -> None:
    actuator.emulator.faults.go_silent()
    time.sleep(seconds)
    actuator.emulator.faults.resume()


def _drain(q: queue.Queue[Any]) -> list[Any]:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


def _figures(rows: np.ndarray, runner: SessionRunner, actuator: Any) -> dict[str, Any]:
    t = rows[:, FIELD_INDEX["t_s"]]
    tau = rows[:, FIELD_INDEX["tau_nm"]]
    qd = rows[:, FIELD_INDEX["qd_rad_s"]]
    flags = rows[:, FIELD_INDEX["flags"]].astype(np.int64)
    step = np.abs(np.diff(tau))
    start = step[t[1:] <= 0.2]
    exercise = (flags[1:] & int(SampleFlag.WIND_DOWN | SampleFlag.SAFE_STOP | SampleFlag.FADE_IN)) == 0
    steady = step[exercise & (t[1:] > 1.5)]
    stale = (flags & int(SampleFlag.STALE_FEEDBACK | SampleFlag.LATE_TICK)) != 0
    gap_ticks = np.flatnonzero(stale)
    after = sorted({int(k) + j for k in gap_ticks for j in range(4) if int(k) + j < len(step)})
    release = (flags & int(SampleFlag.WIND_DOWN)) != 0
    release &= (flags & int(SampleFlag.TORQUE_RAMP)) != 0
    return {
        "outcome": str(runner.outcome),
        "first_command_delay_ms": 1000.0 * runner.first_command_delay_s,
        "start_max_step_nm": float(start.max()) if len(start) else 0.0,
        "steady_rms_step_nm": float(np.sqrt(np.mean(steady**2))) if len(steady) else float("nan"),
        "steady_max_step_nm": float(steady.max()) if len(steady) else float("nan"),
        "late_max_step_nm": float(step[after].max()) if after else 0.0,
        "gaps": len(gap_ticks),
        "release_max_speed_rad_s": float(np.abs(qd[release]).max()) if release.any() else float("nan"),
        "replies_missing": getattr(actuator, "replies_missing", 0),
    }


COLUMNS = [
    "first_command_delay_ms",
    "start_max_step_nm",
    "steady_rms_step_nm",
    "steady_max_step_nm",
    "late_max_step_nm",
    "gaps",
    "release_max_speed_rad_s",
]


def _table(runs: list[dict[str, Any]]) -> None:
    print("run  " + "  ".join(f"{c:>24}" for c in COLUMNS) + "  outcome")
    for i, r in enumerate(runs):
        print(f"{i:>3}  " + "  ".join(f"{r[c]:>24.3f}" for c in COLUMNS) + f"  {r['outcome']}")


@contextlib.contextmanager
def cpu_load(n: int) -> Iterator[None]:
    """``n`` CPU-bound programs beside the runs, ended afterwards."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(0.5 if n else 0.0)
        yield
    finally:
        for p in hogs:
            p.kill()
            p.wait()


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    worst = {c: float(max(r[c] for r in runs)) for c in COLUMNS}
    return {
        "worst": worst,
        "median_steady_rms_step_nm": float(np.median([r["steady_rms_step_nm"] for r in runs])),
        "outcomes": sorted({r["outcome"] for r in runs}),
        "targets_met": {
            "first_command_within_2_ms": worst["first_command_delay_ms"] <= 2.0,
            "start_step_at_most_steady_max_step": all(r["start_max_step_nm"] <= r["steady_max_step_nm"] for r in runs),
            "start_step_at_most_steady_rms_step": all(r["start_max_step_nm"] <= r["steady_rms_step_nm"] for r in runs),
            "start_step_below_1_nm": worst["start_max_step_nm"] < 1.0,
            "late_step_below_1_nm": worst["late_max_step_nm"] < 1.0,
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=4.0, help="length of each exercise")
    parser.add_argument("--gap-ms", type=float, default=5.0, help="reply gap injected mid-exercise (0: none)")
    parser.add_argument("--reference-runs", type=int, default=5, help="sessions on sim, the baseline of this run")
    parser.add_argument("--motor", choices=("thread", "process", "both"), default="thread", help="default thread")
    parser.add_argument("--load", type=int, default=0, help="CPU-bound programs beside the runs (default 0)")
    args = parser.parse_args()
    placements = ("thread", "process") if args.motor == "both" else (args.motor,)
    by_placement: dict[str, list[dict[str, Any]]] = {p: [] for p in placements}
    with cpu_load(args.load):
        for _ in range(args.runs):
            for placement in placements:
                run = run_session("can-emulated", args.seconds, args.gap_ms, motor_process=placement == "process")
                by_placement[placement].append(run)
        reference = [run_session("sim", args.seconds, 0.0) for _ in range(args.reference_runs)]
    for placement, runs in by_placement.items():
        print(f"can-emulated, motor in its own {placement}:")
        _table(runs)
    if reference:
        print("sim (reference, no gap):")
        _table(reference)
    summary = {
        "benchmark": "can_sessions",
        "runs": args.runs,
        "seconds": args.seconds,
        "gap_ms": args.gap_ms,
        "load_processes": args.load,
        "motor": {placement: _summary(runs) for placement, runs in by_placement.items()},
        "sim_reference": {c: float(max(r[c] for r in reference)) for c in COLUMNS} if reference else None,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
