"""Benchmark: identification accuracy, R2 separation and fit time on random subjects.

For each of ``--subjects`` seeded random subjects (body mass 45-110 kg, height
1.5-1.95 m through :class:`SubjectParams`; A 0.1-0.6 N m, B 0.2-2 N m s/rad, K 0.5-6
N m/rad, q_r within 0.15 rad of hanging), on the offline pendulum session (encoder
2^17 counts/rev; optional angle noise and actuator delay):

1. a relaxed session of ``--trials`` trials (release up to 30 s, ended by settling):
   R2 of each trial, and the identification from all trials with the holds as
   the scale ("known-torque segment");
2. the same session with the ``spastic`` reflex preset: R2 of each trial;
3. one trial whose release lasts exactly 10 s: the identification's wall time (the
   target is under 2 s) and its accuracy.

The controller's feed-forward model is the subject's anthropometric default (A, B, K,
q_r of :class:`SubjectParams`' defaults), not the truth. The start angle is lowered
for legs the actuator cannot hold near extension (:func:`feasible_start_angle_rad`);
the swing range is widened to [-2.9, 0.1] rad so that very loose legs are not cut by
the supervisor. The identification is not told the actuator delay.

Targets (over the subjects identified; ``every_subject_identified`` says whether any
was refused): J, tau_g, B and K within 5 % of truth, A within 20 %, q_r within 0.02 rad,
R2 lower with the spastic reflex than relaxed on every subject, the 10 s fit under 2 s
(wall clock; its CPU time is printed too, since the machine may be shared). The last
line printed is one JSON object with the worst case of each figure.

Usage: ``python benchmarks/identification.py [--subjects 20] [--seed 1] [--noise-rad 0]
[--delay-ticks 0] [--trials 3]``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from control_core.identification import IdentificationError, identify_pendulum
from control_core.pendulum import (
    PendulumIndexError,
    PendulumProtocol,
    PendulumSimConfig,
    feasible_start_angle_rad,
    pendulum_indices,
    simulate_pendulum,
)
from control_core.pendulum.recorded import pendulum_trials
from control_core.plant import EncoderParams, PlantParams
from control_core.reflex import RELAXED_REFLEX, SPASTIC_REFLEX, ReflexParams
from control_core.subject import SubjectParams

TARGET_REL = {"J": 0.05, "tau_g": 0.05, "B": 0.05, "K": 0.05, "A": 0.20}
TARGET_Q_R_RAD = 0.02
TARGET_FIT_S = 2.0


@dataclass(frozen=True)
class Case:
    """One random subject and its true plant."""

    subject: SubjectParams
    plant: PlantParams
    model: PlantParams
    start_angle_rad: float


def random_cases(n: int, seed: int) -> list[Case]:
    """``n`` subjects drawn from the physiological ranges of the module docstring."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n):
        subject = SubjectParams(
            code=f"R{i:02d}",
            body_mass_kg=float(rng.uniform(45.0, 110.0)),
            height_m=float(rng.uniform(1.5, 1.95)),
            coulomb_nm=float(rng.uniform(0.1, 0.6)),
            viscous_nm_s_rad=float(rng.uniform(0.2, 2.0)),
            stiffness_nm_rad=float(rng.uniform(0.5, 6.0)),
            rest_angle_rad=float(-0.5 * math.pi + rng.uniform(-0.15, 0.15)),
        )
        plant = subject.plant()
        default = SubjectParams(code="model", body_mass_kg=subject.body_mass_kg, height_m=subject.height_m)
        start = feasible_start_angle_rad(
            PendulumProtocol(), plant.gravity_torque_nm, plant.stiffness_nm_rad, plant.rest_angle_rad, 18.0
        )
        cases.append(Case(subject, plant, default.plant(), start))
    return cases


def _config(case: Case, reflex: ReflexParams, args: argparse.Namespace, seed: int) -> PendulumSimConfig:
    return PendulumSimConfig(
        plant=case.plant,
        model=case.model,
        encoder=EncoderParams(),
        reflex=reflex,
        noise_rad=args.noise_rad,
        actuator_delay_ticks=args.delay_ticks,
        seed=seed,
    )


def _r2s(protocol: PendulumProtocol, config: PendulumSimConfig) -> tuple[list[float], Any]:
    rec = simulate_pendulum(protocol, config)
    if rec.outcome != "completed":
        raise RuntimeError(f"session {rec.outcome}: {rec.reason}")
    c = rec.columns
    r2 = []
    for k in range(protocol.trials):
        m = (rec.trial == k) & (rec.phase == 3)
        r2.append(pendulum_indices(c["t_s"][m], c["q_rad"][m], c["qd_rad_s"][m]).r2)
    return r2, rec


def _errors(params: dict[str, float], truth: PlantParams) -> dict[str, float]:
    sym = truth.paper_symbols()
    out = {n: abs(params[n] - sym[n]) / sym[n] for n in TARGET_REL}
    out["q_r"] = abs(params["q_r"] - sym["q_r"])
    return out


def run_case(case: Case, args: argparse.Namespace, index: int) -> dict[str, Any]:
    """Every figure of one subject."""
    base = PendulumProtocol(start_angle_rad=case.start_angle_rad, swing_min_rad=-2.9)
    protocol = PendulumProtocol(**{**base.to_dict(), "trials": args.trials, "max_release_s": 30.0})
    out: dict[str, Any] = {"subject": case.subject.code, "truth": case.plant.paper_symbols()}
    try:
        r2_relaxed, rec = _r2s(protocol, _config(case, RELAXED_REFLEX, args, 10 * index))
        r2_spastic, _ = _r2s(protocol, _config(case, SPASTIC_REFLEX, args, 10 * index + 1))
        out.update(r2_relaxed=r2_relaxed, r2_spastic=r2_spastic)
    except (PendulumIndexError, RuntimeError) as exc:
        out["failure"] = f"R2: {exc}"
        return out
    try:
        fit = identify_pendulum(pendulum_trials(rec.columns))
        out.update(params=fit.params, errors=_errors(fit.params, case.plant), vaf_percent=fit.vaf_percent)
        ten = PendulumProtocol(**{**base.to_dict(), "trials": 1, "min_release_s": 10.0, "max_release_s": 10.0})
        rec10 = simulate_pendulum(ten, _config(case, RELAXED_REFLEX, args, 10 * index + 2))
        cpu0 = time.process_time()
        fit10 = identify_pendulum(pendulum_trials(rec10.columns))
        cpu = time.process_time() - cpu0
        out.update(fit_10s_s=fit10.fit_time_s, fit_10s_cpu_s=cpu, errors_10s=_errors(fit10.params, case.plant))
    except (IdentificationError, RuntimeError) as exc:
        out["failure"] = f"identification: {exc}"
    return out


def summarise(results: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    """Worst cases over the subjects that ran to the end."""
    ok = [r for r in results if "failure" not in r]
    worst = {n: max(r["errors"][n] for r in ok) for n in (*TARGET_REL, "q_r")} if ok else {}
    worst_10 = {n: max(r["errors_10s"][n] for r in ok) for n in (*TARGET_REL, "q_r")} if ok else {}
    with_r2 = [r for r in results if "r2_spastic" in r]
    gaps = [min(r["r2_relaxed"]) - max(r["r2_spastic"]) for r in with_r2]
    times = [r["fit_10s_s"] for r in ok]
    cpu_times = [r["fit_10s_cpu_s"] for r in ok]
    met = {n: worst.get(n, math.inf) <= TARGET_REL[n] for n in TARGET_REL}
    met["q_r"] = worst.get("q_r", math.inf) <= TARGET_Q_R_RAD
    met["r2_separation"] = bool(gaps) and min(gaps) > 0.0 and len(with_r2) == len(results)
    met["fit_time"] = bool(times) and max(times) < TARGET_FIT_S
    met["every_subject_identified"] = len(ok) == len(results)
    return {
        "benchmark": "identification",
        "subjects": len(results),
        "completed": len(ok),
        "seed": args.seed,
        "trials": args.trials,
        "noise_rad": args.noise_rad,
        "delay_ticks": args.delay_ticks,
        "worst_rel_error": {n: worst[n] for n in TARGET_REL} if ok else {},
        "worst_q_r_error_rad": worst.get("q_r"),
        "worst_10s_swing": worst_10,
        "r2": {
            "relaxed_min": min(min(r["r2_relaxed"]) for r in with_r2) if with_r2 else None,
            "spastic_max": max(max(r["r2_spastic"]) for r in with_r2) if with_r2 else None,
            "worst_gap": min(gaps) if gaps else None,
        },
        "fit_time_10s_swing_s": {"worst": max(times), "median": statistics.median(times)} if times else {},
        "fit_cpu_10s_swing_s": {"worst": max(cpu_times), "median": statistics.median(cpu_times)} if cpu_times else {},
        "worst_vaf_percent": min(r["vaf_percent"] for r in ok) if ok else None,
        "targets_met": met,
        "failures": [f"{r['subject']}: {r['failure']}" for r in results if "failure" in r],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--noise-rad", type=float, default=0.0, help="angle noise (std, rad) before quantisation")
    parser.add_argument("--delay-ticks", type=int, default=0, help="actuator delay in 1 ms ticks")
    parser.add_argument("--trials", type=int, default=3)
    args = parser.parse_args(argv)
    results = []
    began = time.perf_counter()
    for i, case in enumerate(random_cases(args.subjects, args.seed)):
        r = run_case(case, args, i)
        results.append(r)
        if "failure" in r:
            print(f"{r['subject']}: FAILED {r['failure']}")
            continue
        e = r["errors"]
        print(
            f"{r['subject']}: J {e['J']:.2%} tau_g {e['tau_g']:.2%} A {e['A']:.2%} B {e['B']:.2%} K {e['K']:.2%} "
            f"q_r {e['q_r']:.4f} rad | R2 relaxed {min(r['r2_relaxed']):.3f} spastic {max(r['r2_spastic']):.3f} "
            f"| 10 s fit {r['fit_10s_s']:.2f} s (CPU {r['fit_10s_cpu_s']:.2f} s)"
        )
    summary = summarise(results, args)
    summary["wall_s"] = time.perf_counter() - began
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
