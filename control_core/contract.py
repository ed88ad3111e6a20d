"""The contract between the control loop and everything that reads its output.

One home for what the loop hands out and what readers may rely on:

- the **sample row**: one tuple per tick in :data:`SAMPLE_FIELDS` order, with the
  units of :data:`SAMPLE_UNITS`; ``flags`` is a bit mask of :class:`SampleFlag`;
- the derived **tracking error** :func:`error_rad` (``q_des_rad - q_rad``, measured);
- the **event kinds** of the loop (:class:`EventKind`) and the :class:`Event` record;
- the **outcomes** a loop can end with (:class:`Outcome`);
- the loop's **period** by default, :data:`PERIOD_S` (1 kHz, the paper's).

The runtime, the shared-memory ring, the recorder, the telemetry, the CSV export, the
batch simulator and the web page (through ``GET /api/contract``) use these names;
nothing else defines them. What a layer adds on top is defined by that layer: the
session store's row status (running, the outcomes, and aborted) lives in
``sessions.status``, and its own event kinds there too.

JSON has no NaN: :func:`finite_or_none` is the one rule for writing values out.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, overload

import numpy as np

PERIOD_S = 0.001
"""The loop's period unless a session says otherwise (1 kHz): one sample row per tick."""

SAMPLE_FIELDS: tuple[str, ...] = (
    "tick",
    "t_s",
    "q_des_rad",
    "q_rad",
    "qd_rad_s",
    "tau_nm",
    "proxy_rad",
    "kp",
    "ki",
    "kd",
    "tau_h_nm",
    "flags",
)
"""Field order of a sample tuple."""

SAMPLE_UNITS: Mapping[str, str] = MappingProxyType(
    {
        "tick": "",
        "t_s": "s",
        "q_des_rad": "rad",
        "q_rad": "rad",
        "qd_rad_s": "rad/s",
        "tau_nm": "N m",
        "proxy_rad": "rad",
        "kp": "N m/rad",
        "ki": "N m/(rad s)",
        "kd": "N m s/rad",
        "tau_h_nm": "N m",
        "flags": "",
    }
)
"""Unit of each field (empty for counts and bit masks)."""

SAMPLE_DESCRIPTIONS: Mapping[str, str] = MappingProxyType(
    {
        "tick": "loop tick number, contiguous from 0 within a session",
        "t_s": "session time (tick times the period)",
        "q_des_rad": "desired knee angle",
        "q_rad": "measured knee angle (0 = full extension, -pi/2 = hanging)",
        "qd_rad_s": "measured (derived) knee velocity",
        "tau_nm": "torque actually written to the actuator",
        "proxy_rad": "proxy position p (PSMC/APSMC); the desired angle for PID/APID",
        "kp": "proportional gain in use",
        "ki": "integral gain in use",
        "kd": "derivative gain in use",
        "tau_h_nm": "wearer torque (simulated value; NaN when unknown)",
        "flags": "SampleFlag bits",
    }
)

FIELD_INDEX: Mapping[str, int] = MappingProxyType({name: i for i, name in enumerate(SAMPLE_FIELDS)})
"""Position of each field in the sample tuple."""

ANALOG_FIELDS: tuple[str, ...] = SAMPLE_FIELDS[2:11]
"""The float fields after ``t_s`` and before ``flags``."""

Sample = tuple[int, float, float, float, float, float, float, float, float, float, float, int]
"""One tick's sample, in :data:`SAMPLE_FIELDS` order (tick and flags are ints)."""


class SampleFlag(enum.IntFlag):
    """Per-tick condition bits stored with every sample."""

    NONE = 0
    TORQUE_SATURATED = 1 << 0
    """The controller's output was clamped (or the proxy left the sliding surface)."""
    KP_LIMIT = 1 << 1
    """A gain limit (min, max or rate) held Kp this tick."""
    KI_LIMIT = 1 << 2
    """A gain limit held Ki this tick."""
    KD_LIMIT = 1 << 3
    """A gain limit held Kd this tick."""
    SAFE_STOP = 1 << 4
    """The supervisor's safe stop is in progress."""
    LATE_TICK = 1 << 5
    """This tick started after one or more deadlines had passed."""
    STALE_FEEDBACK = 1 << 6
    """No fresh actuator reading this tick."""
    FADE_IN = 1 << 7
    """The trajectory is still fading in from the start angle."""
    WIND_DOWN = 1 << 8
    """The exercise is over: the leg is brought to rest and the torque released."""
    TORQUE_RAMP = 1 << 9
    """The torque written is ramped: the law's authority below one (fading in at the start, released
    at the end), or brought back from the held command to the law's after a ridden stall."""
    HELD_OUTPUT = 1 << 10
    """The reading was stale: the law was not stepped and its last output was held."""


PROTOCOL_PHASE_SHIFT = 11
"""Lowest bit of the protocol phase code in ``flags`` (bits 11-13).

A protocol with phases (the pendulum test: lift, hold, release, return) writes its
phase code there at every tick; 0 means no such protocol. The codes belong to the
protocol (``control_core.pendulum.protocol.PendulumPhase``)."""
PROTOCOL_PHASE_MASK = 0b111 << PROTOCOL_PHASE_SHIFT
"""Bits of ``flags`` holding the protocol phase code."""

EXERCISE_EXCLUDED = SampleFlag.WIND_DOWN | SampleFlag.SAFE_STOP
"""Samples with any of these bits are not part of the exercise (summaries leave them out)."""


GAIN_LIMIT_FLAGS: tuple[tuple[str, SampleFlag], ...] = (
    ("kp", SampleFlag.KP_LIMIT),
    ("ki", SampleFlag.KI_LIMIT),
    ("kd", SampleFlag.KD_LIMIT),
)
"""Gain name and the flag that says a limit held it."""


def gain_limit_names(flags: int) -> list[str]:
    """Names of the gains whose limit bit is set in ``flags`` (in kp, ki, kd order)."""
    return [name for name, bit in GAIN_LIMIT_FLAGS if flags & bit]


@overload
def error_rad(q_des_rad: float, q_rad: float) -> float: ...
@overload
def error_rad(q_des_rad: np.ndarray, q_rad: np.ndarray) -> np.ndarray: ...
def error_rad(q_des_rad: Any, q_rad: Any) -> Any:
    """The tracking error ``q_des_rad - q_rad`` (scalars or arrays alike)."""
    return q_des_rad - q_rad


def sample_dict(sample: Sample) -> dict[str, float | int]:
    """Name the fields of a sample."""
    return dict(zip(SAMPLE_FIELDS, sample, strict=True))


class EventKind(enum.StrEnum):
    """Kinds of event the control loop (or its runner) emits."""

    START = "start"
    STOP = "stop"
    """An operator asked for the normal stop."""
    ESTOP = "estop"
    """An operator's emergency stop."""
    SAFETY_TRIP = "safety_trip"
    """The supervisor (or the runner's watchdog) tripped: a fault."""
    GAIN_LIMIT = "gain_limit"
    """A gain reached a limit (first tick of each episode)."""
    LIMITS_CHANGED = "limits_changed"
    WIND_DOWN = "wind_down"
    """The exercise is over (completed or stopped): the leg is being brought to rest."""
    QUEUE_OVERFLOW = "queue_overflow"
    STALL = "stall"
    """The loop stalled and rode it through (within what the leg allows); ``data``:
    ``stall_ms`` (how long the motor held its command beyond a period), ``budget_ms``."""
    PROTOCOL_PHASE = "protocol_phase"
    """A protocol with phases (the pendulum test) entered a phase; ``data``: ``trial`` (1-based), ``phase``."""
    END = "end"
    """Last event of a session; ``data`` holds the outcome, timing and counters."""


class Outcome(enum.StrEnum):
    """How a control loop ended."""

    COMPLETED = "completed"
    """The exercise ran to its end; the leg was brought to rest, then released."""
    STOPPED = "stopped"
    """An operator (or the server's shutdown) stopped it; the leg was brought to rest, then released."""
    ESTOPPED = "estopped"
    """An operator's emergency stop: the short safe stop."""
    FAULTED = "faulted"
    """A safety check tripped, the device failed, or the control process died: the safe stop."""


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened in a session, stamped with the loop tick.

    Attributes:
        kind: An :class:`EventKind`, or a kind of the layer that emitted it.
        tick: Loop tick it refers to.
        t_s: Session time of that tick.
        reason: Human-readable text.
        data: JSON-serialisable details.
        wall_time_s: Unix time it was created.
    """

    kind: str
    tick: int
    t_s: float
    reason: str = ""
    data: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = field(default_factory=time.time)


def finite_or_none(value: Any) -> Any:
    """``value`` with NaN and infinities replaced by None, recursively (JSON has no NaN).

    numpy scalars become Python numbers, numpy arrays and tuples become lists, mapping
    keys become text.
    """
    if isinstance(value, np.ndarray):
        return [finite_or_none(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value


def contract_description() -> dict[str, Any]:
    """The contract as plain JSON (served at ``GET /api/contract`` for the page and scripts)."""
    return {
        "sample_fields": [
            {"name": n, "unit": SAMPLE_UNITS[n], "description": SAMPLE_DESCRIPTIONS[n]} for n in SAMPLE_FIELDS
        ],
        "flags": {flag.name: int(flag) for flag in SampleFlag if flag.name and flag is not SampleFlag.NONE},
        "gain_limit_flags": {name: int(bit) for name, bit in GAIN_LIMIT_FLAGS},
        "protocol_phase": {"shift": PROTOCOL_PHASE_SHIFT, "mask": PROTOCOL_PHASE_MASK},
        "event_kinds": [str(k) for k in EventKind],
        "outcomes": [str(o) for o in Outcome],
    }
