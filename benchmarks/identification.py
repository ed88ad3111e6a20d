"""Benchmark: the pendulum test's identification on random legs, under real sensor conditions.

``--subjects`` legs are drawn by :func:`testbed.sensor_conditions.random_legs` (around
the presets A and B: body mass 49-108 kg, height 1.50-1.90 m, A, B, K and q_r each
scaled by 0.5-1.5; a third of them spastic). Each leg's 3-trial test runs on the
offline session under every condition of ``--conditions``
(:data:`testbed.sensor_conditions.CONDITIONS`: clean, quantised (AK encoder, 0.38
mrad), noise (0.5 mrad), delay (1-2 ms), friction (stick-slip), realistic (all of
them)), and is analysed by the server's own pipeline
(:func:`sessions.reports.pendulum.analyse`, the passive model and, when refused, the
reflex model). The controller starts from the anthropometric model, not the truth.

Per condition: the median and worst error of each parameter over the legs identified,
the count refused (and why), the count flagged (and why), the results outside the
targets returned without a flag, the 95 % interval coverage (value +- 1.96 standard
errors containing the truth), and the fit time (wall and CPU, worst over spastic legs).
A first fit, not counted, loads the compiled model loops beforehand (``warm_up_s``).
The process runs one BLAS thread, as the server's fits do (:mod:`orthosis`).

Targets per condition: J, tau_g, B, K within 5 %, A within 20 %, q_r within 0.02 rad
for every result returned without a flag; no recording refused (every simulated test is
one a clinician would keep); coverage of the 95 % intervals in 90-98 %; a spastic
3-trial fit under 3 s of CPU. The last line printed is one JSON object with
``target_met`` per condition; the exit status is 1 when ``realistic`` (if run) misses.

Usage: ``python benchmarks/identification.py [--seed 1] [--subjects 30]
[--conditions clean,quantised,noise,delay,friction,realistic]``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import orthosis  # noqa: F401  (before numpy: one BLAS thread, as the server's fits run)
from control_core.identification import IdentificationError
from sessions.reports.pendulum import analyse
from testbed.sensor_conditions import CONDITIONS, Leg, random_legs, recorded_test

TARGET_REL = {"J": 0.05, "tau_g": 0.05, "B": 0.05, "K": 0.05, "A": 0.20}
TARGET_Q_R_RAD = 0.02
TARGET_COVERAGE = (0.90, 0.98)
TARGET_SPASTIC_FIT_CPU_S = 3.0
SYMBOLS = (*TARGET_REL, "q_r")


def errors_of(params: dict[str, float], truth: dict[str, float]) -> dict[str, float]:
    """Relative error of each parameter, absolute (rad) for q_r."""
    out = {n: abs(params[n] - truth[n]) / truth[n] for n in TARGET_REL}
    out["q_r"] = abs(params["q_r"] - truth["q_r"])
    return out


def reason_kind(reason: str) -> str:
    """A refusal or flag with its numbers left out, to count alike reasons together."""
    return re.sub(r"[-+]?\d+(\.\d+)?", "#", reason)


def within_targets(errors: dict[str, float]) -> bool:
    return all(errors[n] <= TARGET_REL[n] for n in TARGET_REL) and errors["q_r"] <= TARGET_Q_R_RAD


def run_one(leg: Leg, condition: str) -> dict[str, Any]:
    """One leg's test under one condition, identified as the server would."""
    out: dict[str, Any] = {"leg": leg.subject.code, "spastic": leg.spastic, "condition": condition}
    try:
        record, facts = recorded_test(leg, CONDITIONS[condition])
    except RuntimeError as exc:
        out["refused"] = f"the test itself: {exc}"
        return out
    out.update(facts)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    try:
        answer = analyse(record)
    except IdentificationError as exc:
        out["refused"] = str(exc)
        return out
    finally:
        out["fit_cpu_s"] = time.process_time() - cpu0
        out["fit_wall_s"] = time.perf_counter() - wall0
    ident = answer["identification"]
    truth = leg.plant.paper_symbols()
    out["errors"] = errors_of(ident["params"], truth)
    out["flags"] = list(ident.get("flags") or [])
    out["reflex_fitted"] = answer["reflex_fitted"]
    out["covered"] = {}
    for n in SYMBOLS:
        se = ident["std_errors"].get(n)
        if se is not None:
            out["covered"][n] = abs(ident["params"][n] - truth[n]) <= 1.96 * se
    return out


def warm_up_s(legs: list[Leg]) -> float:
    """The wall time of a first fit in this process, which loads the compiled model loops once.

    The server's worker pays it once too, at its first identification; counted in a
    leg's fit time it would be put down to whichever leg came first. A spastic leg
    under realistic sensors takes every loop (reflex, stick-slip) the legs will need.
    """
    leg = next((leg for leg in legs if leg.spastic), legs[0])
    began = time.perf_counter()
    run_one(leg, "realistic")
    return time.perf_counter() - began


def summarise(condition: str, results: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures and targets of one condition."""
    fitted = [r for r in results if "errors" in r]
    refused = [r for r in results if "refused" in r]
    flagged = [r for r in fitted if r["flags"]]
    unflagged_misses = [r["leg"] for r in fitted if not r["flags"] and not within_targets(r["errors"])]
    errors: dict[str, dict[str, float]] = {}
    for n in SYMBOLS:
        values = [r["errors"][n] for r in fitted]
        errors[n] = {"median": statistics.median(values), "worst": max(values)} if values else {}
    covered = [c for r in fitted for c in r["covered"].values()]
    coverage = sum(covered) / len(covered) if covered else math.nan
    spastic_cpu = [r["fit_cpu_s"] for r in results if r["spastic"] and "fit_cpu_s" in r]
    met = {
        "unflagged_within_targets": bool(fitted) and not unflagged_misses,
        "none_refused": not refused,
        "coverage": TARGET_COVERAGE[0] <= coverage <= TARGET_COVERAGE[1],
        "spastic_fit_time": bool(spastic_cpu) and max(spastic_cpu) < TARGET_SPASTIC_FIT_CPU_S,
    }
    return {
        "legs": len(results),
        "fitted": len(fitted),
        "errors": errors,
        "refused": len(refused),
        "refused_reasons": dict(Counter(reason_kind(r["refused"]) for r in refused)),
        "flagged": len(flagged),
        "flag_reasons": dict(Counter(reason_kind(f) for r in flagged for f in r["flags"])),
        "unflagged_outside_targets": unflagged_misses,
        "spastic_fitted_as_passive": sum(1 for r in fitted if r["spastic"] and not r["reflex_fitted"]),
        "coverage_95": coverage,
        "fit_cpu_s": {
            "median": statistics.median(r["fit_cpu_s"] for r in results if "fit_cpu_s" in r) if results else None,
            "worst_spastic": max(spastic_cpu) if spastic_cpu else None,
        },
        "target_met": all(met.values()),
        "targets": met,
    }


def _line(r: dict[str, Any]) -> str:
    kind = "spastic" if r["spastic"] else "relaxed"
    if "refused" in r:
        return f"{r['condition']:>9} {r['leg']} {kind}: REFUSED {r['refused']}"
    e = r["errors"]
    text = " ".join(f"{n} {e[n]:.1%}" for n in TARGET_REL) + f" q_r {e['q_r']:.3f} rad"
    model = "reflex" if r["reflex_fitted"] else "passive"
    flags = f" flags: {'; '.join(r['flags'])}" if r["flags"] else ""
    missed = [n for n, ok in r["covered"].items() if not ok]
    cover = f", interval misses {' '.join(missed)}" if missed else ""
    timing = f"{r['fit_wall_s']:.2f} s ({r['fit_cpu_s']:.2f} s CPU)"
    return f"{r['condition']:>9} {r['leg']} {kind}: {text} | {model} model, {timing}{cover}{flags}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--subjects", type=int, default=30)
    parser.add_argument("--conditions", default=",".join(CONDITIONS))
    args = parser.parse_args(argv)
    names = [c.strip() for c in args.conditions.split(",") if c.strip()]
    unknown = [c for c in names if c not in CONDITIONS]
    if unknown or not names:
        print(f"--conditions: unknown {', '.join(unknown) or '(none given)'}; known: {', '.join(CONDITIONS)}")
        return 2
    began = time.perf_counter()
    legs = random_legs(args.subjects, args.seed)
    warm_up = warm_up_s(legs)
    print(f"first fit in this process (loading the compiled model loops; not counted below): {warm_up:.2f} s")
    summary: dict[str, Any] = {}
    for name in names:
        results = []
        for leg in legs:
            r = run_one(leg, name)
            print(_line(r), flush=True)
            results.append(r)
        summary[name] = summarise(name, results)
    out = {
        "benchmark": "identification",
        "seed": args.seed,
        "subjects": args.subjects,
        "conditions": summary,
        "target_met": {name: s["target_met"] for name, s in summary.items()},
        "warm_up_s": warm_up,
        "wall_s": time.perf_counter() - began,
    }
    print(json.dumps(out))
    return 1 if "realistic" in summary and not summary["realistic"]["target_met"] else 0


if __name__ == "__main__":
    sys.exit(main())
