"""The wearer's muscular torque tau_h, driven by an EMG envelope.

Three stages, each pure:

1. An EMG envelope u_emg(t) in mV (rectified and smoothed, as the paper's processing
   gives: high-pass 30 Hz, denoise, full-wave rectification): a baseline plus bursts.
2. Activation dynamics (first order, faster on the rise than on the decay, as in
   Zajac's muscle model): ``a' = (u - a) / tau``, tau = tau_act when u > a, tau_deact
   otherwise, with u = u_emg / emg_max_mv clipped to [0, 1].
3. Torque: ``tau_h = direction * max_torque_nm * a``. The vastus medialis is a knee
   extensor, so ``direction = +1`` pushes towards extension (larger q).

The paper's disturbance test (Fig. 7): the subject activates the vastus medialis
against the orthosis; the EMG rises by about 0.03 mV near 2 s and 0.02 mV near 3 s.
:data:`PAPER_DISTURBANCE` reproduces that scenario. Its maximum torque and the EMG
normalisation are assumptions (the paper gives no torque).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import NamedTuple

from control_core.reflex import SPASTIC_REFLEX, ReflexParams
from control_core.validation import ParameterError, require_finite, require_non_negative, require_positive


@dataclass(frozen=True, slots=True)
class EmgBurst:
    """A raised-cosine burst of the EMG envelope.

    Attributes:
        centre_s: Time of the peak.
        width_s: Full duration of the burst.
        amplitude_mv: Rise of the envelope at the peak.
    """

    centre_s: float
    width_s: float
    amplitude_mv: float

    def __post_init__(self) -> None:
        require_finite("centre_s", self.centre_s)
        require_positive("width_s", self.width_s)
        require_non_negative("amplitude_mv", self.amplitude_mv)

    def envelope_mv(self, t_s: float) -> float:
        x = (t_s - self.centre_s) / self.width_s
        if abs(x) >= 0.5:
            return 0.0
        return self.amplitude_mv * 0.5 * (1.0 + math.cos(2.0 * math.pi * x))


@dataclass(frozen=True, slots=True)
class WearerParams:
    """EMG-driven wearer torque model.

    Attributes:
        bursts: EMG bursts above the baseline.
        baseline_mv: Resting envelope level.
        emg_max_mv: Envelope at full activation (maximum voluntary contraction).
        activation_time_s: Activation time constant.
        deactivation_time_s: Deactivation time constant.
        max_torque_nm: Torque at full activation.
        direction: +1 extension (vastus medialis), -1 flexion.
    """

    bursts: tuple[EmgBurst, ...] = ()
    baseline_mv: float = 0.0
    emg_max_mv: float = 0.05
    activation_time_s: float = 0.04
    deactivation_time_s: float = 0.08
    max_torque_nm: float = 10.0
    direction: float = 1.0

    def __post_init__(self) -> None:
        require_non_negative("baseline_mv", self.baseline_mv)
        require_positive("emg_max_mv", self.emg_max_mv)
        require_positive("activation_time_s", self.activation_time_s)
        require_positive("deactivation_time_s", self.deactivation_time_s)
        require_non_negative("max_torque_nm", self.max_torque_nm)
        if self.direction not in (1.0, -1.0):
            raise ParameterError("direction", f"must be +1 (extension) or -1 (flexion), got {self.direction!r}")

    def emg_mv(self, t_s: float) -> float:
        """EMG envelope at ``t_s``."""
        return self.baseline_mv + sum(b.envelope_mv(t_s) for b in self.bursts)


class WearerState(NamedTuple):
    """Muscle activation in [0, 1]."""

    activation: float


class WearerOutput(NamedTuple):
    """EMG envelope, activation and torque at one step."""

    emg_mv: float
    activation: float
    torque_nm: float


def wearer_step(params: WearerParams, state: WearerState, t_s: float, dt_s: float) -> tuple[WearerState, WearerOutput]:
    """Advance the activation by ``dt_s`` (exact first-order step) and return the torque."""
    emg = params.emg_mv(t_s)
    u = min(max(emg / params.emg_max_mv, 0.0), 1.0)
    a = state.activation
    tau = params.activation_time_s if u > a else params.deactivation_time_s
    a = u + (a - u) * math.exp(-dt_s / tau)
    return WearerState(a), WearerOutput(emg, a, params.direction * params.max_torque_nm * a)


RELAXED = WearerParams()
"""A relaxed wearer (tau_h = 0), as in the paper's tracking test."""

PAPER_DISTURBANCE = WearerParams(
    bursts=(
        EmgBurst(centre_s=2.0, width_s=0.5, amplitude_mv=0.03),
        EmgBurst(centre_s=3.0, width_s=0.5, amplitude_mv=0.02),
    ),
    baseline_mv=0.002,
    emg_max_mv=0.05,
    max_torque_nm=10.0,
    direction=1.0,
)
"""The paper's disturbance scenario: vastus medialis bursts of 0.03 mV near 2 s and
0.02 mV near 3 s; with the assumed 0.05 mV maximum and 10 N m at full activation the
wearer pushes with up to about 6 N m towards extension."""


class WearerPreset(enum.StrEnum):
    """Names of the simulated wearer presets."""

    RELAXED = "relaxed"
    PAPER_DISTURBANCE = "paper_disturbance"
    SPASTIC = "spastic"


WEARER_PRESETS: dict[str, WearerParams] = {
    WearerPreset.RELAXED: RELAXED,
    WearerPreset.PAPER_DISTURBANCE: PAPER_DISTURBANCE,
    WearerPreset.SPASTIC: RELAXED,
}
"""The EMG-driven torque of each simulated wearer preset (``spastic``: none; its
resistance is the stretch reflex of :data:`WEARER_REFLEXES`)."""

WEARER_REFLEXES: dict[str, ReflexParams] = {WearerPreset.SPASTIC: SPASTIC_REFLEX}
"""The stretch reflex of the presets that have one (:mod:`control_core.reflex`)."""


def wearer_reflex(name: str) -> ReflexParams | None:
    """The stretch reflex of wearer preset ``name`` (None when it has none)."""
    return WEARER_REFLEXES.get(name)


@dataclass(frozen=True, slots=True)
class ConstantPush:
    """A constant wearer torque from ``start_s`` on (used to push a leg past its range)."""

    torque_nm: float
    start_s: float = 0.0
    bursts: tuple[EmgBurst, ...] = field(default=())
