"""Sobol indices (SALib) of a sweep sampled on a Saltelli design: which factor drives which metric.

The design lives in the unit cube (each factor's value is its distribution's inverse
CDF at the design point), so the indices are computed against that cube; the same
design serves every population.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sweeps.claims import table_ii_scores
from sweeps.config import SweepConfig
from sweeps.frame import Frame

NUM_RESAMPLES = 200


def outputs(config: SweepConfig, f: Frame) -> dict[str, np.ndarray]:
    """Metrics analysed: RMSE per law, APSMC - PSMC, overshoot per law, trips, agreement with Table II."""
    out: dict[str, np.ndarray] = {}
    for pop in config.populations:
        p = pop.name
        if "tracking" in config.tests:
            for k in config.laws:
                out[f"tracking RMSE {k.upper()} ({p})"] = f[(p, k)]["tracking.rmse_rad"]
            if "apsmc" in config.laws and "psmc" in config.laws:
                diff = f[(p, "apsmc")]["tracking.rmse_rad"] - f[(p, "psmc")]["tracking.rmse_rad"]
                out[f"RMSE APSMC - PSMC ({p})"] = diff
        if "safety" in config.tests:
            for k in config.laws:
                out[f"safety overshoot {k.upper()} ({p})"] = f[(p, k)]["safety.overshoot_rad"]
        trips = [f[(p, k)][f"{t}.tripped"] for k in config.laws for t in config.tests]
        out[f"any safe stop ({p})"] = np.any(np.stack(trips), axis=0).astype(np.float64)
    scores = table_ii_scores(config, f)
    if scores is not None:
        out["Table II pairwise orders holding (share)"] = scores[0]
        out["Table II RMSEs within x2 (share)"] = scores[1]
    return out


def sobol_indices(config: SweepConfig, f: Frame) -> dict[str, Any]:
    """First-order and total indices (with 95 % confidence half-widths) per metric and factor."""
    from SALib.analyze import sobol

    d = len(config.factors)
    problem = {"num_vars": d, "names": list(config.factors), "bounds": [[0.0, 1.0]] * d}
    result: dict[str, Any] = {"factors": list(config.factors), "base_samples": config.base_samples, "metrics": {}}
    for name, y in outputs(config, f).items():
        y = np.asarray(y, dtype=np.float64)
        if y.shape[0] != config.base_samples * (d + 2) or not np.all(np.isfinite(y)):
            result["metrics"][name] = {"skipped": "not finite in every case"}
            continue
        if np.ptp(y) == 0.0:
            result["metrics"][name] = {"skipped": "constant over the sweep"}
            continue
        si = sobol.analyze(problem, y, calc_second_order=False, num_resamples=NUM_RESAMPLES, seed=config.seed)
        result["metrics"][name] = {
            factor: {"S1": float(si["S1"][j]), "S1_conf": float(si["S1_conf"][j]), "ST": float(si["ST"][j]),
                     "ST_conf": float(si["ST_conf"][j])}
            for j, factor in enumerate(config.factors)
        }  # fmt: skip
    return result
