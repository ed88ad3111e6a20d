"""Numbers of a sweep's report: per-law statistics, paired comparisons, trips.

:func:`summarise` turns the dataset into a plain-JSON dictionary; the paper's claims
(:mod:`sweeps.claims`) and the Sobol indices (:mod:`sweeps.sensitivity`)
are added to it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pyarrow as pa

from control_core.batch import REASON_NAMES
from sweeps.claims import evaluate_claims, table_ii_conditions
from sweeps.config import SweepConfig
from sweeps.frame import Frame, beats, frame
from sweeps.sensitivity import sobol_indices


def _stats(values: np.ndarray) -> dict[str, float | None]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "median": None, "p05": None, "p95": None, "n": 0}
    p05, med, p95 = np.percentile(v, [5, 50, 95])
    return {"mean": float(v.mean()), "median": float(med), "p05": float(p05), "p95": float(p95), "n": int(v.size)}


def _law_summary(config: SweepConfig, cols: dict[str, np.ndarray]) -> dict[str, Any]:
    out: dict[str, Any] = {"trip_fraction": {}, "trip_reasons": {}}
    for test in config.tests:
        tripped = cols[f"{test}.tripped"].astype(bool)
        out["trip_fraction"][test] = float(tripped.mean())
        reasons = cols[f"{test}.trip_reason"][tripped]
        out["trip_reasons"][test] = {REASON_NAMES[int(r)]: int(np.sum(reasons == r)) for r in np.unique(reasons)}
    if "tracking" in config.tests:
        out["rmse_rad"] = _stats(cols["tracking.rmse_rad"])
        out["max_abs_torque_nm"] = _stats(cols["tracking.max_abs_torque_nm"])
        out["saturated_fraction"] = _stats(cols["tracking.saturated_fraction"])
        out["stale_fraction"] = _stats(cols["tracking.stale_fraction"])
        out["gain_limit_hits"] = {
            g: {"mean": float(np.mean(cols[f"tracking.{g}_limit_hits"])),
                "cases_with_hits": float(np.mean(cols[f"tracking.{g}_limit_hits"] > 0))}
            for g in ("kp", "ki", "kd")
        }  # fmt: skip
        out["final_gains"] = {g: _stats(cols[f"tracking.final_{g}"]) for g in ("kp", "ki", "kd")}
    if "safety" in config.tests:
        out["safety_overshoot_rad"] = _stats(cols["safety.overshoot_rad"])
        out["safety_peak_speed_rad_s"] = _stats(cols["safety.peak_speed_towards_target_rad_s"])
        out["safety_saturated_fraction"] = _stats(cols["safety.saturated_fraction"])
    if "disturbance" in config.tests:
        out["disturbance_error_in_bursts_rad"] = _stats(cols["disturbance.max_abs_error_in_window_rad"])
        out["disturbance_error_caused_rad"] = _stats(cols["disturbance.max_abs_deviation_in_window_rad"])
    return out


def p_beats(config: SweepConfig, f: Frame) -> dict[str, dict[str, float | None]]:
    """P(APSMC beats PSMC) and P(APID beats PID) per population (None when a law is missing)."""
    out: dict[str, dict[str, float | None]] = {}
    for pop in config.populations:
        row: dict[str, float | None] = {}
        for a, b in (("apsmc", "psmc"), ("apid", "pid")):
            ok = a in config.laws and b in config.laws and "tracking" in config.tests
            row[f"{a}_beats_{b}"] = float(np.mean(beats(f, pop.name, a, b))) if ok else None
        out[pop.name] = row
    return out


def summarise(config: SweepConfig, table: pa.Table) -> dict[str, Any]:
    """Everything the report shows, as plain JSON types."""

    f = frame(config, table)
    n_rows = table.num_rows
    summary: dict[str, Any] = {
        "meta": {
            "cases": config.cases, "rows": n_rows, "seed": config.seed, "chunks": config.n_chunks,
            "populations": [p.name for p in config.populations], "laws": list(config.laws),
            "tests": list(config.tests), "preset": config.preset, "friction": config.friction,
            "supervisor": config.supervisor, "sensitivity": config.sensitivity, "factors": list(config.factors),
            "base_samples": config.base_samples, "durations_s": config.durations_s,
            "distributions": {p.name: {k: d.describe() for k, d in p.distributions.items() if d.varies}
                              for p in config.populations},
        },
        "by_law": {p.name: {k: _law_summary(config, f[(p.name, k)]) for k in config.laws} for p in config.populations},
        "p_beats": p_beats(config, f),
    }  # fmt: skip
    summary["trip_fraction_any"] = {
        test: float(np.mean(np.concatenate([f[key][f"{test}.tripped"] for key in f]).astype(bool)))
        for test in config.tests
    }
    summary["claims"] = evaluate_claims(config, f)
    summary["table_ii"] = table_ii_conditions(config, f)
    summary["sobol"] = sobol_indices(config, f) if config.sensitivity else None
    safe: dict[str, Any] = _json_safe(summary)
    return safe


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
