"""What the control loop hands out: per-tick samples, events and snapshots.

A sample is a plain tuple in the order of :data:`SAMPLE_FIELDS` (a tuple is the
cheapest thing to build 1000 times a second). The recorder and any consumer index it
with these names; :func:`sample_dict` turns one into a mapping.

``flags`` is a bit mask of :class:`SampleFlag`.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from typing import Any

SAMPLE_FIELDS: tuple[str, ...] = (
    "tick",  # int, loop tick number, contiguous from 0 within a session
    "t_s",  # session time
    "q_des_rad",  # desired angle
    "q_rad",  # measured angle
    "qd_rad_s",  # measured (derived) velocity
    "tau_nm",  # torque actually written to the actuator
    "proxy_rad",  # proxy position p (PSMC/APSMC), q_des for PID/APID
    "kp",
    "ki",
    "kd",
    "tau_h_nm",  # wearer torque (simulated value, or estimate; NaN when unknown)
    "flags",  # int, SampleFlag bits
)
"""Field order of a sample tuple."""

Sample = tuple[int, float, float, float, float, float, float, float, float, float, float, int]


class SampleFlag(enum.IntFlag):
    """Per-tick condition bits stored with every sample."""

    NONE = 0
    TORQUE_SATURATED = 1 << 0  # controller output clamped to the torque limit
    KP_LIMIT = 1 << 1  # a gain limit (min, max or rate) held Kp this tick
    KI_LIMIT = 1 << 2
    KD_LIMIT = 1 << 3
    SAFE_STOP = 1 << 4  # the supervisor's safe stop is in progress
    LATE_TICK = 1 << 5  # this tick started after its deadline + the lateness bound
    STALE_FEEDBACK = 1 << 6  # no fresh actuator reading this tick
    FADE_IN = 1 << 7  # trajectory is still fading in from the start angle


def sample_dict(sample: Sample) -> dict[str, float | int]:
    """Name the fields of a sample."""
    return dict(zip(SAMPLE_FIELDS, sample, strict=True))


def snapshot_dict(
    state: str, status: str, reason: str, sample: Sample | None, dropped_samples: int
) -> dict[str, Any]:
    """The snapshot both runners publish: loop state, the latest sample, its error."""
    snap: dict[str, Any] = {"state": state, "status": status, "reason": reason}
    if sample is None:
        return snap
    snap.update(sample_dict(sample))
    snap["error_rad"] = sample[2] - sample[3]
    snap["safety_reason"] = reason
    snap["dropped_samples"] = dropped_samples
    return snap


class EventKind(enum.StrEnum):
    """Kinds of session event."""

    START = "start"
    STOP = "stop"  # stop requested by an operator
    ESTOP = "estop"
    SAFETY_TRIP = "safety_trip"
    GAIN_LIMIT = "gain_limit"  # a gain reached a limit (first tick of each episode)
    LIMITS_CHANGED = "limits_changed"
    QUEUE_OVERFLOW = "queue_overflow"
    END = "end"  # last event of a session; data holds status and summary
    RECORDER_ERROR = "recorder_error"


class SessionStatus(enum.StrEnum):
    """How a session ended (or that it is still running)."""

    RUNNING = "running"
    COMPLETED = "completed"
    STOPPED = "stopped"
    FAULTED = "faulted"
    ABORTED = "aborted"


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened in a session, stamped with the loop tick."""

    kind: EventKind
    tick: int
    t_s: float
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = field(default_factory=time.time)
