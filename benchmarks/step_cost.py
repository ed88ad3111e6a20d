"""Benchmark: cost of one closed-loop step (controller + plant + measurement).

For each of the four laws, the loop of :func:`control_core.simulate.simulate` is run
bare (trajectory, encoder measurement, control law, plant with 4 sub-steps; no wearer,
no recording) over a 1 Hz sine on subject A, and then :func:`simulate` itself (with
the wearer model and the time-series recording). Each figure is the best of several
repetitions.

Printed: microseconds per step (target <= 10 us, so a 10-minute session of 600 000
steps simulates in under 6 s), simulated seconds per wall second at 1 kHz, and the
wall time a 10-minute session would take with :func:`simulate`. The last line is one
JSON object with the figures.

Usage: ``python benchmarks/step_cost.py [--steps 100000] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

from control_core.controllers import CONTROLLER_KINDS, controller_preset, initial_state, step_function
from control_core.plant import EncoderParams, PlantState, measure_init, measure_step, plant_step
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import Sine

DT_S = 0.001
TARGET_US = 10.0
SESSION_STEPS = 600_000


def bare_loop_s(kind: str, steps: int) -> float:
    """Wall time of ``steps`` bare closed-loop steps of law ``kind``."""
    plant = subject_preset("A").plant()
    params = controller_preset(kind)
    traj = Sine(duration_s=steps * DT_S)
    enc = EncoderParams()
    step = step_function(kind)
    position = traj.position
    q0 = position(0.0)
    pstate = PlantState(q0, traj.velocity(0.0))
    mstate = measure_init(enc, q0)
    cstate = initial_state(params)
    start = time.perf_counter()
    for k in range(steps):
        mstate, meas = measure_step(enc, mstate, pstate.angle_rad, DT_S)
        cstate, out = step(params, cstate, position(k * DT_S), meas.angle_rad, DT_S)
        pstate = plant_step(plant, pstate, out.torque_nm, 0.0, DT_S, 4)
    return time.perf_counter() - start


def simulate_s(kind: str, steps: int) -> float:
    """Wall time of :func:`simulate` over ``steps`` steps."""
    traj = Sine(duration_s=(steps - 1) * DT_S)
    start = time.perf_counter()
    simulate(subject_preset("A").plant(), controller_preset(kind), traj, initial_velocity_rad_s=traj.velocity(0.0))
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; exit status 1 if a law misses the target."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="steps per measurement (default 100000)")
    parser.add_argument("--repeats", type=int, default=3, help="repetitions, best kept (default 3)")
    args = parser.parse_args(argv)
    figures: dict[str, dict[str, float]] = {}
    print(f"closed-loop step cost, subject A, 1 Hz sine, dt {DT_S * 1e3:g} ms, best of {args.repeats} x {args.steps}")
    print(f"{'law':<7}{'bare us/step':>14}{'sim s/wall s':>14}{'simulate() us/step':>20}{'10-min session (s)':>20}")
    for kind in CONTROLLER_KINDS:
        bare = min(bare_loop_s(kind, args.steps) for _ in range(args.repeats)) / args.steps
        full = min(simulate_s(kind, args.steps) for _ in range(args.repeats)) / args.steps
        figures[kind] = {
            "us_per_step": round(bare * 1e6, 3),
            "sim_s_per_wall_s": round(DT_S / bare, 1),
            "simulate_us_per_step": round(full * 1e6, 3),
            "simulate_sim_s_per_wall_s": round(DT_S / full, 1),
            "ten_minute_session_s": round(full * SESSION_STEPS, 2),
        }
        f = figures[kind]
        print(
            f"{kind:<7}{f['us_per_step']:>14.2f}{f['sim_s_per_wall_s']:>14.0f}{f['simulate_us_per_step']:>20.2f}"
            f"{f['ten_minute_session_s']:>20.2f}"
        )
    worst = max(f["us_per_step"] for f in figures.values())
    worst_full = max(f["simulate_us_per_step"] for f in figures.values())
    met = worst <= TARGET_US
    print(f"worst bare step {worst:.2f} us (target <= {TARGET_US:g} us): {'ok' if met else 'MISSED TARGET'}")
    print(f"worst simulate() step {worst_full:.2f} us")
    result = {
        "benchmark": "step_cost",
        "python": platform.python_version(),
        "steps": args.steps,
        "repeats": args.repeats,
        "target_us_per_step": TARGET_US,
        "controllers": figures,
        "worst_us_per_step": worst,
        "worst_simulate_us_per_step": worst_full,
        "target_met": met,
    }
    print(json.dumps(result))
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
