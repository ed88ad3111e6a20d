"""Figures of merit computed from one closed-loop run.

Each function takes a :class:`~control_core.simulate.SimulationResult` (or plain arrays)
and returns plain floats, so the results can go straight into JSON.

Safety test definitions (paper Fig. 8: the sine until 2.5 s, then a constant -0.2 rad):

- *overshoot*: how far the true angle passes the final target in the direction of
  travel (the sign of ``final - q`` at the switch), over the time after the switch;
  0 if it never passes it.
- *reach*: the angle enters the band ``|q - final| <= tolerance`` and stays inside it
  until the end of the run; the reach time is measured from the switch. A controller
  "reaches the target" when that happens within ``deadline`` after the switch.
  The tolerance is not zero because every fixed-gain law here settles with a
  steady-state error against gravity of about ``tau_static / Kp`` (gravity plus
  passive stiffness over the proportional gain; Ki = 2 removes it only slowly): about
  0.04 rad at -0.2 rad for subject A. Defaults: 0.05 rad within 3.5 s.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from control_core.contract import SampleFlag
from control_core.controllers import ControllerParams
from control_core.plant import PlantParams, static_torque_nm
from control_core.simulate import SimulationResult

FloatArray = npt.NDArray[np.float64]

SAFETY_TOLERANCE_RAD = 0.05
"""Half-width of the band around the safety test's target counted as "reached"."""

SAFETY_DEADLINE_S = 3.5
"""Time after the switch within which the band must be reached (and kept)."""

SMOOTH_OVERSHOOT_RAD = 0.02
"""Overshoot below which a safety-test response counts as free of overshoot."""


def overshoot_rad(t_s: FloatArray, q_rad: FloatArray, switch_time_s: float, final_rad: float) -> float:
    """How far ``q`` passes ``final_rad`` after the switch, in the direction of travel.

    Args:
        t_s: Sample times.
        q_rad: Angle at those times.
        switch_time_s: Time of the jump of the target.
        final_rad: Target after the jump.

    Returns:
        The largest excursion beyond the target (rad), 0 if the angle never passes it.
    """
    after = t_s >= switch_time_s
    if not np.any(after):
        return 0.0
    q_after = q_rad[after]
    direction = math.copysign(1.0, final_rad - float(q_after[0]))
    return max(0.0, float(np.max(direction * (q_after - final_rad))))


def reach_time_s(
    t_s: FloatArray,
    q_rad: FloatArray,
    switch_time_s: float,
    final_rad: float,
    tolerance_rad: float = SAFETY_TOLERANCE_RAD,
) -> float | None:
    """Time from the switch after which ``|q - final| <= tolerance`` holds to the end.

    Returns:
        Seconds after the switch, or None if the angle is outside the band at the end
        of the run.
    """
    after = t_s >= switch_time_s
    t_after = t_s[after]
    outside = np.abs(q_rad[after] - final_rad) > tolerance_rad
    if t_after.size == 0 or outside[-1]:
        return None
    if not np.any(outside):
        return float(t_after[0] - switch_time_s)
    last_outside = int(np.flatnonzero(outside)[-1])
    return float(t_after[last_outside + 1] - switch_time_s)


def peak_speed_towards_rad_s(
    t_s: FloatArray, q_rad: FloatArray, qd_rad_s: FloatArray, switch_time_s: float, final_rad: float
) -> float:
    """Largest speed towards the target after the switch (how violently the leg moves)."""
    after = t_s >= switch_time_s
    if not np.any(after):
        return 0.0
    direction = math.copysign(1.0, final_rad - float(q_rad[after][0]))
    return max(0.0, float(np.max(direction * qd_rad_s[after])))


def gain_summary(result: SimulationResult) -> dict[str, dict[str, float]]:
    """Initial, final, minimum and maximum of each gain, and the relative change."""
    out: dict[str, dict[str, float]] = {}
    for name in ("kp", "ki", "kd"):
        series = result[name]
        initial = float(getattr(result.controller, name))
        final = float(series[-1])
        rel = (final - initial) / initial if initial else (0.0 if final == initial else math.inf)
        out[name] = {
            "initial": initial,
            "final": final,
            "min": float(np.min(series)),
            "max": float(np.max(series)),
            "relative_change": rel,
        }
    return out


def gains_within_limits(result: SimulationResult) -> bool:
    """Every gain sample lies inside the law's gain limits (always true for fixed gains)."""
    ctrl: ControllerParams = result.controller
    if ctrl.kind not in ("apid", "apsmc"):
        return all(bool(np.all(result[n] == getattr(ctrl, n))) for n in ("kp", "ki", "kd"))
    lim = ctrl.gain_limits
    return all(
        bool(np.all(result[n] >= getattr(lim, f"{n}_min")) and np.all(result[n] <= getattr(lim, f"{n}_max")))
        for n in ("kp", "ki", "kd")
    )


def torque_within_limit(result: SimulationResult) -> bool:
    """The commanded torque never exceeds the controller's or the plant's limit."""
    limit = min(result.controller.torque_limit_nm, result.plant.torque_limit_nm)
    return result.max_abs_torque_nm() <= limit


def run_summary(result: SimulationResult) -> dict[str, Any]:
    """Metrics common to every run."""
    e = np.abs(result.true_error_rad)
    return {
        "rmse_rad": result.rmse_rad(),
        "max_abs_error_rad": float(np.max(e)),
        "max_abs_torque_nm": result.max_abs_torque_nm(),
        "torque_limit_nm": min(result.controller.torque_limit_nm, result.plant.torque_limit_nm),
        "torque_within_limit": torque_within_limit(result),
        "saturated_fraction": float(
            np.mean((result["flags"].astype(np.int64) & int(SampleFlag.TORQUE_SATURATED)) != 0)
        ),
        "torque_step_rms_nm": float(np.sqrt(np.mean(np.diff(result["tau_nm"]) ** 2))) if len(e) > 1 else 0.0,
        "gains": gain_summary(result),
        "gains_within_limits": gains_within_limits(result),
        "gain_limit_hits": dict(result.gain_limit_hits),
    }


def safety_summary(
    result: SimulationResult,
    switch_time_s: float,
    final_rad: float,
    *,
    tolerance_rad: float = SAFETY_TOLERANCE_RAD,
    deadline_s: float = SAFETY_DEADLINE_S,
) -> dict[str, Any]:
    """Safety-test metrics (see the module docstring for the definitions)."""
    t, q = result["t_s"], result["q_true_rad"]
    reach = reach_time_s(t, q, switch_time_s, final_rad, tolerance_rad)
    after = t >= switch_time_s
    out = run_summary(result)
    out.update(
        {
            "overshoot_rad": overshoot_rad(t, q, switch_time_s, final_rad),
            "reach_time_s": reach,
            "reached": reach is not None and reach <= deadline_s,
            "final_error_rad": float(final_rad - q[-1]),
            "predicted_static_error_rad": predicted_static_error_rad(result.plant, result.controller, final_rad),
            "peak_speed_towards_target_rad_s": peak_speed_towards_rad_s(
                t, q, result["qd_rad_s"], switch_time_s, final_rad
            ),
            "max_abs_torque_after_switch_nm": float(np.max(np.abs(result["tau_nm"][after]))) if np.any(after) else 0.0,
        }
    )
    return out


def predicted_static_error_rad(plant: PlantParams, controller: ControllerParams, angle_rad: float) -> float:
    """Steady-state error of a proportional hold at ``angle_rad``: tau_static / Kp."""
    return static_torque_nm(plant, angle_rad) / controller.kp if controller.kp else math.inf


def window_max_abs_error_rad(result: SimulationResult, t_from_s: float, t_to_s: float) -> float:
    """Largest |q_des - q| within [t_from, t_to]."""
    t = result["t_s"]
    mask = (t >= t_from_s) & (t <= t_to_s)
    return float(np.max(np.abs(result.true_error_rad[mask]))) if np.any(mask) else 0.0


def max_abs_deviation_rad(
    result: SimulationResult, reference: SimulationResult, t_from_s: float, t_to_s: float
) -> float:
    """Largest |error - reference error| within [t_from, t_to] (same time grid from t = 0).

    With ``reference`` the same run without the wearer's torque, this is the error the
    wearer's push causes.
    """
    t = result["t_s"]
    mask = (t >= t_from_s) & (t <= t_to_s)
    n = int(np.count_nonzero(mask))
    idx = np.flatnonzero(mask)
    ref_t = reference["t_s"]
    if n == 0 or idx[-1] >= ref_t.size:
        raise ValueError("reference run does not cover the window")
    if not np.allclose(ref_t[idx], t[idx]):
        raise ValueError("runs are not on the same time grid")
    return float(np.max(np.abs(result.true_error_rad[idx] - reference.true_error_rad[idx])))
