"""Parameter, state and output types shared by the four control laws."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import NamedTuple

from control_core.controllers.gains import GainLimits, Gains
from control_core.validation import ParameterError, require_non_negative, require_positive


class ControllerKind(enum.StrEnum):
    """The four laws of the paper."""

    PID = "pid"
    APID = "apid"
    PSMC = "psmc"
    APSMC = "apsmc"


CONTROLLER_KINDS: tuple[str, ...] = tuple(k.value for k in ControllerKind)
ADAPTIVE_KINDS = frozenset({ControllerKind.APID, ControllerKind.APSMC})
PROXY_KINDS = frozenset({ControllerKind.PSMC, ControllerKind.APSMC})


@dataclass(frozen=True, slots=True)
class AdaptationRates:
    """Adaptation rate lambda of each gain (the paper uses one lambda for all three)."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        require_non_negative("adaptation.kp", self.kp)
        require_non_negative("adaptation.ki", self.ki)
        require_non_negative("adaptation.kd", self.kd)


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Everything a control law needs besides its state.

    Attributes:
        kind: One of ``pid``, ``apid``, ``psmc``, ``apsmc``.
        kp, ki, kd: Initial gains (fixed for PID and PSMC).
        h_s: H of the sliding surface (PSMC/APSMC): the time constant of the recovery
            from a large error.
        force_limit_nm: F, the proxy's sliding-mode force bound (PSMC/APSMC).
        torque_limit_nm: Output clamp of every law (the actuator limit).
        adaptation: lambda per gain (APID/APSMC).
        gain_limits: Bounds applied inside the adaptive laws.
    """

    kind: str
    kp: float = 300.0
    ki: float = 2.0
    kd: float = 7.0
    h_s: float = 0.5
    force_limit_nm: float = 18.0
    torque_limit_nm: float = 18.0
    adaptation: AdaptationRates = field(default_factory=AdaptationRates)
    gain_limits: GainLimits = field(default_factory=GainLimits)

    def __post_init__(self) -> None:
        if self.kind not in CONTROLLER_KINDS:
            raise ParameterError("kind", f"unknown controller {self.kind!r}; known: {', '.join(CONTROLLER_KINDS)}")
        require_non_negative("kp", self.kp)
        require_non_negative("ki", self.ki)
        require_non_negative("kd", self.kd)
        require_positive("h_s", self.h_s)
        require_positive("force_limit_nm", self.force_limit_nm)
        require_positive("torque_limit_nm", self.torque_limit_nm)
        if self.kind in ADAPTIVE_KINDS:
            self.gain_limits.check_gains(Gains(self.kp, self.ki, self.kd))
        if self.kind in PROXY_KINDS and self.kd <= 0 and self.kp <= 0 and self.ki <= 0:
            raise ParameterError("kp", "a proxy controller needs at least one non-zero gain")

    @property
    def gains(self) -> Gains:
        """Initial gains."""
        return Gains(self.kp, self.ki, self.kd)


class ControllerState(NamedTuple):
    """Explicit memory of a control law.

    For PSMC/APSMC ``a1``, ``a2`` are a_{k-1}, a_{k-2} (a is the integral of proxy minus
    measured position, paper eq. 9). For PID/APID ``a1`` is the integral of the error and
    ``a2`` is unused. ``e_prev`` is the previous tracking error. ``started`` is False
    until the first step, which initialises the memory from the first error (no
    derivative kick).
    """

    a1: float
    a2: float
    e_prev: float
    kp: float
    ki: float
    kd: float
    started: bool


class ControllerOutput(NamedTuple):
    """What a control law returns each step.

    Attributes:
        torque_nm: Commanded torque, within ``torque_limit_nm``.
        proxy_rad: Proxy position p = q + a' (PSMC/APSMC); the desired angle for PID/APID.
        kp, ki, kd: Gains after this step's adaptation (used from the next step on).
        limit_bits: Which gain limits held a gain this step (KP/KI/KD_LIMIT_BIT).
        saturated: The torque was clamped (PID/APID) or the proxy left the sliding
            surface because |f*| > F (PSMC/APSMC).
    """

    torque_nm: float
    proxy_rad: float
    kp: float
    ki: float
    kd: float
    limit_bits: int
    saturated: bool


def initial_state(params: ControllerParams) -> ControllerState:
    """Fresh memory for a law with ``params``' initial gains."""
    return ControllerState(0.0, 0.0, 0.0, params.kp, params.ki, params.kd, False)
