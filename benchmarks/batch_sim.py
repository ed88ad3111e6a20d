"""Benchmark: closed-loop steps per second of the batch simulator against the scalar one.

Both run the same kind of case (subject A, the tracking sine, the four laws in turn,
the plant with 4 sub-steps, the encoder model, the wearer model): the batch simulator
``--cases`` cases for ``--seconds`` s at 1 kHz in one call, the scalar
:func:`control_core.simulate.simulate` a few cases one after the other. The batch
figure excludes the one-time compilation of the numba kernel (a warm-up call first).

Printed: both rates, their ratio and the back end; the last line is one JSON object.
Target: at least 1e7 steps/s for the batch simulator (1,000 cases x 10 s in about 1 s).

Usage: ``python benchmarks/batch_sim.py [--cases 1000] [--seconds 10] [--backend auto]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

from control_core.batch import BatchCase, simulate_batch, steps_for
from control_core.controllers import CONTROLLER_KINDS, controller_preset
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import Sine

DT_S = 0.001
TARGET_STEPS_PER_S = 1e7


def batch_rate(n_cases: int, seconds: float, backend: str, repeats: int) -> tuple[float, str]:
    """Best steps/s of ``repeats`` batch runs, and the back end used."""
    plant = subject_preset("A").plant()
    traj = Sine(duration_s=seconds)
    cases = [
        BatchCase(plant, controller_preset(CONTROLLER_KINDS[i % 4]), traj, initial_velocity_rad_s=traj.velocity(0.0))
        for i in range(n_cases)
    ]
    used = simulate_batch(cases[:4], duration_s=0.01, backend=backend).backend
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate_batch(cases, duration_s=seconds, backend=backend)
        best = min(best, time.perf_counter() - t0)
    return n_cases * steps_for(seconds, DT_S) / best, used


def scalar_rate(seconds: float) -> float:
    """Steps/s of :func:`simulate`, one case per law."""
    plant = subject_preset("A").plant()
    traj = Sine(duration_s=seconds)
    t0 = time.perf_counter()
    for kind in CONTROLLER_KINDS:
        simulate(plant, controller_preset(kind), traj, initial_velocity_rad_s=traj.velocity(0.0))
    return len(CONTROLLER_KINDS) * steps_for(seconds, DT_S) / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; exit status 0 (the figures say whether the target is met)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--scalar-seconds", type=float, default=2.0)
    parser.add_argument("--backend", default="auto", choices=("auto", "numba", "numpy"))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    scalar = scalar_rate(args.scalar_seconds)
    batch, backend = batch_rate(args.cases, args.seconds, args.backend, args.repeats)
    ratio = batch / scalar
    print(f"scalar simulate(): {scalar:,.0f} steps/s")
    print(f"batch ({backend}, {args.cases} cases x {args.seconds:g} s): {batch:,.0f} steps/s")
    verdict = "met" if batch >= TARGET_STEPS_PER_S else "NOT met"
    print(f"ratio: {ratio:,.0f}x; target {TARGET_STEPS_PER_S:.0e} steps/s {verdict}")
    summary = {
        "benchmark": "batch_sim",
        "backend": backend,
        "cases": args.cases,
        "seconds": args.seconds,
        "scalar_steps_per_s": round(scalar),
        "batch_steps_per_s": round(batch),
        "ratio": round(ratio, 1),
        "target_steps_per_s": TARGET_STEPS_PER_S,
        "target_met": batch >= TARGET_STEPS_PER_S,
        "python": platform.python_version(),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
