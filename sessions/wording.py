"""A session told in a therapist's words: its ending, its events, its configuration.

Storage and the API stay in SI units; these texts are what the page, the reports and
the exports show. Knee angles are given as flexion in degrees (0 deg = full extension,
the plant's ``q_rad = 0``; the hanging leg, ``q_rad = -pi/2``, is 90 deg of flexion;
a negative flexion is named hyperextension).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from control_core.angles import angle_words, deg_or_none

ENDINGS: dict[str, str] = {
    "starting": "Starting",
    "running": "Running",
    "completed": "Completed",
    "stopped": "Stopped by the operator",
    "estopped": "Ended by E-STOP",
    "faulted": "Stopped by a safety check",
    "aborted": "Aborted: the software stopped before the session ended",
    "refused": "Not started: the start was refused (nothing moved)",
}
"""The title of each session status."""

LAWS: dict[str, str] = {
    "apsmc": "APSMC (adaptive proxy)",
    "psmc": "PSMC (proxy)",
    "apid": "APID (adaptive PID)",
    "pid": "PID",
}
"""The control laws' names (short enough for the Run form's select at 1024 px)."""

EXERCISES: dict[str, str] = {
    "sine": "Knee swing",
    "hold": "Hold a position",
    "min_jerk": "Smooth move",
    "pendulum": "Pendulum test",
    "safety_step": "Safety step test",
}
"""Clinical names of the trajectory kinds."""

SIDES: dict[str, str] = {"left": "left side", "right": "right side", "both": "both sides", "": "not given"}
"""A patient's affected side in words."""

ENDINGS_SHORT: dict[str, str] = {
    "starting": "Starting",
    "running": "Running",
    "completed": "Completed",
    "stopped": "Stopped",
    "estopped": "E-STOPPED",
    "faulted": "Safety stop",
    "aborted": "Aborted",
    "refused": "Not started",
}
"""Each session status in a word or two (a table's column, a plot's legend)."""

LIVE_STATES: dict[str, str] = {
    "starting": "starting…",
    "idle": "idle",
    "running": "running",
    "stopping": "bringing the leg to rest",
    "faulted": "stopped by a safety check",
    "estopped": "E-STOPPED",
}
"""The control service's state, as the page's safety bar shows it ("starting" is the
page's own, from a Start until the server has answered it)."""


def vocabulary() -> dict[str, Any]:
    """Every word above, for the page (``GET /api/vocabulary``): it defines none of its own."""
    return {
        "endings": {status: {"title": title, "short": ENDINGS_SHORT[status]} for status, title in ENDINGS.items()},
        "live_states": dict(LIVE_STATES),
        "laws": {kind: {"title": title, "short": kind.upper()} for kind, title in LAWS.items()},
        "exercises": dict(EXERCISES),
        "sides": dict(SIDES),
    }


def span_deg(span_rad: float | None) -> str:
    """An angle difference (range, amplitude, error) in degrees."""
    deg = deg_or_none(span_rad)
    return "—" if deg is None else f"{deg:.1f}°"


def duration_words(seconds: float | None) -> str:
    """``"1 min 05 s"`` or ``"12.5 s"``."""
    if seconds is None or not math.isfinite(seconds):
        return "—"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes = int(seconds // 60)
    return f"{minutes} min {seconds - 60 * minutes:02.0f} s"


def ending(status: str, reason: str) -> dict[str, str]:
    """How a session ended: ``kind`` (the status), ``title`` and ``detail`` in words."""
    title = ENDINGS.get(status, status)
    detail = reason or ""
    if status == "estopped" and "e-stop" in detail:
        who = "the e-stop port" if "e-stop port" in detail else "the operator"
        detail = f"emergency stop pressed ({who}); the torque was released at once"
    elif status == "completed":
        detail = "the exercise ran to its end; the leg was brought to rest"
    elif status == "stopped" and detail in ("", "stopped by operator"):
        detail = "the leg was brought to rest, then released"
    return {"kind": status, "title": title, "detail": detail}


def event_text(kind: str, reason: str, data: Mapping[str, Any]) -> str:
    """One event as a sentence."""
    if kind == "start":
        start = data.get("start_angle_rad")
        where = f" with the knee at {angle_words(start)}" if isinstance(start, (int, float)) else ""
        return f"Session started{where}."
    if kind == "stop":
        return f"Stop requested ({reason or 'operator'})."
    if kind == "estop":
        return f"E-STOP pressed ({reason or 'operator'})."
    if kind == "safety_trip":
        return f"Safety stop: {reason}."
    if kind == "gain_limit":
        gains = ", ".join(g.upper() for g in data.get("gains", [])) or "a gain"
        return f"Gain limit reached: {gains} held at its limit."
    if kind == "limits_changed":
        parts = [name for name in ("safety", "gain_limits") if name in data]
        what = " and ".join("safety limits" if p == "safety" else "gain limits" for p in parts) or "limits"
        return f"The {what} of the running session were changed."
    if kind == "wind_down":
        rest = data.get("rest_angle_rad")
        to = f" to {angle_words(rest)}" if isinstance(rest, (int, float)) else ""
        return f"Exercise over: bringing the leg to rest{to}."
    if kind == "stall":
        stall, budget = data.get("stall_ms"), data.get("budget_ms")
        if isinstance(stall, (int, float)) and isinstance(budget, (int, float)):
            return (
                f"The computer paused the control for {stall:.0f} ms (the leg allowed {budget:.0f} ms); it carried on."
            )
        return "The computer paused the control briefly; it carried on."
    if kind == "queue_overflow":
        return "Some samples could not be recorded (the recorder fell behind)."
    if kind == "recorder_error":
        return f"Recording failed: {reason}."
    if kind == "end":
        status = str(data.get("status", ""))
        return f"Session ended: {ENDINGS.get(status, status).lower()}."
    return f"{kind.replace('_', ' ').capitalize()}: {reason}." if reason else f"{kind.replace('_', ' ').capitalize()}."


def _num(value: Any, unit: str, digits: int = 2) -> str:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        return "—"
    return f"{value:.{digits}f} {unit}".rstrip()


def exercise_lines(trajectory: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The exercise (trajectory) in words."""
    kind = str(trajectory.get("kind", ""))
    lines = [("Exercise", EXERCISES.get(kind, kind))]
    angles = {
        "centre_rad": "Middle of the swing",
        "angle_rad": "Position held",
        "start_rad": "From",
        "end_rad": "To",
        "final_rad": "Step to",
    }
    for key, label in angles.items():
        if key in trajectory:
            lines.append((label, angle_words(trajectory[key])))
    if "amplitude_rad" in trajectory:
        lines.append(("Swing", f"± {span_deg(trajectory['amplitude_rad'])}"))
    if "period_s" in trajectory:
        lines.append(("One repetition", duration_words(trajectory["period_s"])))
    if "move_time_s" in trajectory:
        lines.append(("Move time", duration_words(trajectory["move_time_s"])))
    if "duration_s" in trajectory:
        lines.append(("Exercise time", duration_words(trajectory["duration_s"])))
    return lines


def config_lines(config: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A session's configuration as ``{"section", "label", "value", "engineering"}`` lines, in words.

    ``engineering`` marks what an engineer reads (the control law, its starting gains): the
    page folds those lines away and the report leaves them out.
    """
    out: list[dict[str, Any]] = []

    def add(section: str, label: str, value: str, *, engineering: bool = False) -> None:
        out.append({"section": section, "label": label, "value": value, "engineering": engineering})

    for label, value in exercise_lines(config.get("trajectory") or {}):
        add("Exercise", label, value)
    protocol = config.get("protocol")
    if isinstance(protocol, Mapping) and protocol.get("name"):
        add("Exercise", "Protocol", str(protocol["name"]))
    ctl = config.get("controller") or {}
    law = LAWS.get(str(ctl.get("kind", "")), str(ctl.get("kind", "—")))
    add("Assistance", "Control law", law, engineering=True)
    add("Assistance", "Largest assistance torque", _num(ctl.get("force_limit_nm"), "N·m", 1))
    add("Assistance", "Torque limit", _num(config.get("torque_limit_nm"), "N·m", 1))
    add(
        "Assistance",
        "Starting gains",
        f"Kp {_num(ctl.get('kp'), '', 0)}, Ki {_num(ctl.get('ki'), '', 1)}, Kd {_num(ctl.get('kd'), '', 1)}",
        engineering=True,
    )
    safety = config.get("safety") or {}
    if "rom_min_rad" in safety and "rom_max_rad" in safety:
        add(
            "Safety", "Range of motion", f"{angle_words(safety['rom_max_rad'])} to {angle_words(safety['rom_min_rad'])}"
        )
    add("Safety", "Largest speed", _num(deg_or_none(safety.get("velocity_limit_rad_s")), "°/s", 0))
    add("Safety", "Largest tracking error", span_deg(safety.get("tracking_error_limit_rad")))
    add(
        "Session",
        "Device",
        {"sim": "simulated leg", "can": "orthosis (CAN bus)"}.get(
            str(config.get("backend")), str(config.get("backend", "—"))
        ),
    )
    add("Session", "Fade-in", duration_words(config.get("fade_in_s")))
    wearer = str(config.get("wearer") or "")
    if wearer and config.get("backend") == "sim":
        add("Session", "Simulated wearer", wearer.replace("_", " "))
    return out
