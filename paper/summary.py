"""The results dictionary of a finished reproduction: the paper's tables, in plain JSON types.

Built from the runs of :mod:`paper.experiments` (tracking, safety, disturbance, the
sensitivity to H) with the metrics of :mod:`paper.metrics`, for both controller presets.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from control_core.controllers import CONTROLLER_KINDS, controller_preset
from control_core.wearer import PAPER_DISTURBANCE
from paper import metrics
from paper.experiments import (
    PAPER_TABLE_II,
    PLANT_UNITS,
    PRESETS,
    SUBJECTS,
    ReproductionConfig,
    Run,
    burst_window_s,
    preset_suffix,
)


def _by(runs: list[Run], experiment: str) -> dict[tuple[str, str], Run]:
    return {(r.spec.subject, r.spec.controller.kind): r for r in runs if r.spec.experiment == experiment}


def summarise(config: ReproductionConfig, runs: list[Run]) -> dict[str, Any]:
    """The results dictionary (plain JSON types) of a finished reproduction."""
    results: dict[str, Any] = {
        "meta": {
            "paper": "Ding et al., Robust and Safe Control of a Knee Joint Orthosis",
            "config": _config_dict(config),
            "definitions": {
                "rmse_rad": "root-mean-square of q_des - q (true angle) over the whole run, started on the trajectory",
                "overshoot_rad": "how far q passes the final target after the switch, in the direction of travel; "
                "0 if it never does",
                "reached": f"q enters |q - final| <= {config.safety_tolerance_rad:g} rad and stays there to the end, "
                f"within {config.safety_deadline_s:g} s of the switch",
            },
        },
        "paper_table_ii": PAPER_TABLE_II,
        "subjects": {},
        "controllers": {p: {k: dataclasses.asdict(controller_preset(k, p)) for k in CONTROLLER_KINDS} for p in PRESETS},
    }
    for s in SUBJECTS:
        subj = config.subject(s)
        results["subjects"][s] = {
            "params": subj.to_dict(),
            "plant": subj.plant().paper_symbols(),
            "plant_units": PLANT_UNITS,
            "source": "given" if s in dict(config.subjects) else "preset",
        }
    traj = config.safety_trajectory
    for preset in PRESETS:
        sfx = preset_suffix(preset)
        key = "" if preset == "default" else "_paper_preset"
        tracking = _by(runs, f"tracking{sfx}")
        results[f"tracking{key}"] = {
            s: {k: metrics.run_summary(tracking[(s, k)].result) for k in CONTROLLER_KINDS} for s in SUBJECTS
        }
        safety = _by(runs, f"safety{sfx}")
        results[f"safety{key}"] = {
            k: metrics.safety_summary(
                safety[(config.safety_subject, k)].result,
                traj.switch_time_s,
                traj.final_rad,
                tolerance_rad=config.safety_tolerance_rad,
                deadline_s=config.safety_deadline_s,
            )
            for k in CONTROLLER_KINDS
        }
        results[f"disturbance{key}"] = _disturbance(config, runs, sfx)
        results[f"h_sensitivity{key}"] = _h_sensitivity(config, runs, sfx, tracking)
    results["invariants"] = {
        "torque_within_limit": all(metrics.torque_within_limit(r.result) for r in runs),
        "gains_within_limits": all(metrics.gains_within_limits(r.result) for r in runs),
        "runs": len(runs),
    }
    return results


def _config_dict(config: ReproductionConfig) -> dict[str, Any]:
    out = dataclasses.asdict(config)
    out["h_values_s"] = list(config.h_values_s)
    return out


def _disturbance(config: ReproductionConfig, runs: list[Run], sfx: str) -> dict[str, Any]:
    subject = config.disturbance_subject
    relaxed_runs = _by(runs, f"disturbance-relaxed{sfx}") or _by(runs, f"tracking{sfx}")
    window = burst_window_s(PAPER_DISTURBANCE)
    scenarios = {
        name: _disturbance_scenario(_by(runs, f"{name}{sfx}"), relaxed_runs, subject, window)
        for name in ("disturbance", "disturbance-against")
    }
    main = scenarios["disturbance"]["apsmc"]
    return {
        "subject": subject,
        "controller": "apsmc",
        "burst_window_s": list(window),
        "max_abs_error_rad": main["max_abs_error_rad"],
        "max_abs_error_in_bursts_rad": main["max_abs_error_in_bursts_rad"],
        "error_caused_by_wearer_rad": main["error_caused_by_wearer_rad"],
        "max_abs_wearer_torque_nm": main["max_abs_wearer_torque_nm"],
        "max_abs_torque_nm": main["max_abs_torque_nm"],
        "wearer_direction": PAPER_DISTURBANCE.direction,
        "by_controller": scenarios["disturbance"],
        "against_motion": {
            "wearer_direction": -PAPER_DISTURBANCE.direction,
            "by_controller": scenarios["disturbance-against"],
        },
    }


def _disturbance_scenario(
    pushed: dict[tuple[str, str], Run],
    relaxed_runs: dict[tuple[str, str], Run],
    subject: str,
    window: tuple[float, float],
) -> dict[str, Any]:
    t0, t1 = window
    by_ctrl: dict[str, Any] = {}
    for k in CONTROLLER_KINDS:
        res = pushed[(subject, k)].result
        relaxed = relaxed_runs[(subject, k)].result
        summary = metrics.run_summary(res)
        summary.update(
            {
                "max_abs_error_in_bursts_rad": metrics.window_max_abs_error_rad(res, t0, t1),
                "relaxed_max_abs_error_in_bursts_rad": metrics.window_max_abs_error_rad(relaxed, t0, t1),
                "error_caused_by_wearer_rad": metrics.max_abs_deviation_rad(res, relaxed, t0, t1),
                "max_abs_wearer_torque_nm": float(np.max(np.abs(res["tau_h_nm"]))),
                "max_emg_mv": float(np.max(res["emg_mv"])),
            }
        )
        by_ctrl[k] = summary
    return by_ctrl


def _h_sensitivity(
    config: ReproductionConfig, runs: list[Run], sfx: str, tracking: dict[tuple[str, str], Run]
) -> dict[str, Any]:
    out: dict[str, Any] = {"subject": "A"}
    for kind in ("psmc", "apsmc"):
        rows = {f"{tracking[('A', kind)].spec.controller.h_s:g}": tracking[("A", kind)].result.rmse_rad()}
        for h in config.h_values_s:
            rows[f"{h:g}"] = _by(runs, f"tracking-h{h:g}{sfx}")[("A", kind)].result.rmse_rad()
        out[kind] = {"rmse_rad_by_h_s": rows}
    return out
