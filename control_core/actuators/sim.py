"""The simulated leg: the plant of eq. 1 stepped once per tick, seen through an encoder.

Each :meth:`write` advances the plant by one control period with the commanded torque
and the simulated wearer's torque; :meth:`read` returns the quantised angle and the
numerically derived velocity, as the bench's incremental encoder would.

Given a ``clock`` (the loop's time base, e.g. virtual time), the leg follows that clock
instead, as a real motor does: the plant advances in steps of one period up to the
clock's reading, applying the last command until the next one arrives (an AK motor
holds its last command), so a loop that stalls for 30 ms finds the leg 30 ms further
on. Its samples then follow the wall clock (``samples_on_wall_clock``), and the loop
puts them back on its schedule as it does a motor's.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from control_core.actuators.base import Actuator, ActuatorReading
from control_core.contract import PERIOD_S
from control_core.plant import (
    EncoderParams,
    MeasurementState,
    PlantParams,
    PlantState,
    measure_init,
    measure_step,
    plant_step,
)
from control_core.validation import require_non_negative


class SimulatedLeg(Actuator):
    """A simulated shank-orthosis joint.

    Args:
        plant: Plant parameters.
        period_s: Time the plant advances per write (the loop period).
        initial_angle_rad: Starting angle, at rest.
        torque_limit_nm: Command clamp; defaults to the plant's actuator limit.
        encoder: Measurement model.
        substeps: Plant integration sub-steps per period.
        stop_delay_s: How long ``stop()`` takes (0: at once). A slow shutdown, for testing
            what waits for one (a real bus shutdown or a trace flush takes time).
        clock: Follow this clock (see the module docstring); None: one period per write.
    """

    name = "sim"

    def __init__(
        self,
        plant: PlantParams,
        *,
        period_s: float = PERIOD_S,
        initial_angle_rad: float = -1.5,
        torque_limit_nm: float | None = None,
        encoder: EncoderParams | None = None,
        substeps: int = 4,
        stop_delay_s: float = 0.0,
        clock: Callable[[], float] | None = None,
    ) -> None:
        super().__init__(torque_limit_nm=torque_limit_nm or plant.torque_limit_nm)
        self.plant = plant
        self.period_s = period_s
        self.encoder = encoder or EncoderParams()
        self.substeps = substeps
        self.state = PlantState(initial_angle_rad, 0.0)
        self._meas: MeasurementState = measure_init(self.encoder, initial_angle_rad)
        self._tau_h_nm = 0.0
        self._plant_time_s = 0.0
        require_non_negative("stop_delay_s", stop_delay_s)
        self.stop_delay_s = stop_delay_s
        self._clock = clock
        self._timestamp = clock or time.monotonic
        self._applied_nm = 0.0
        self._origin_s = 0.0

    @property
    def samples_on_wall_clock(self) -> bool:  # type: ignore[override]
        """A leg that follows a clock samples on it, like a motor."""
        return self._clock is not None

    def set_wearer_torque(self, tau_h_nm: float) -> None:
        self._tau_h_nm = tau_h_nm

    def _reading(self) -> ActuatorReading:
        now_s = self._timestamp()
        return ActuatorReading(
            angle_rad=self._meas.angle_rad,
            velocity_rad_s=self._meas.velocity_rad_s,
            torque_nm=self.last_command_nm,
            timestamp_s=now_s,
            sample_time_s=now_s if self._clock is not None else self._plant_time_s,
        )

    def _step(self, torque_nm: float) -> None:
        self.state = plant_step(self.plant, self.state, torque_nm, self._tau_h_nm, self.period_s, self.substeps)
        self._meas, _ = measure_step(self.encoder, self._meas, self.state.angle_rad, self.period_s)
        self._plant_time_s += self.period_s

    def _follow_clock(self) -> None:
        """Advance the plant, a period at a time, to the clock's reading under the last command."""
        assert self._clock is not None
        due_s = self._clock() - self._origin_s
        while self._plant_time_s + self.period_s <= due_s + 1e-9:
            self._step(self._applied_nm)

    def _start(self) -> ActuatorReading:
        if self._clock is not None:
            self._origin_s = self._clock()
        return self._reading()

    def _read(self) -> ActuatorReading:
        if self._clock is not None:
            self._follow_clock()
        return self._reading()

    def _write(self, torque_nm: float) -> None:
        if self._clock is None:
            self._step(torque_nm)
            return
        self._follow_clock()
        self._applied_nm = torque_nm

    def _stop(self) -> None:
        self.last_command_nm = 0.0
        if self.stop_delay_s > 0.0:
            time.sleep(self.stop_delay_s)


def torque_capacity_nm(*, plant: PlantParams, torque_limit_nm: float | None = None, **_: object) -> float:
    """Registry capacity for ``sim``: the plant's actuator limit."""
    return plant.torque_limit_nm


def create(
    *,
    plant: PlantParams,
    period_s: float = PERIOD_S,
    initial_angle_rad: float = -1.5,
    torque_limit_nm: float | None = None,
    stop_delay_s: float = 0.0,
    clock: Callable[[], float] | None = None,
    **_: object,
) -> SimulatedLeg:
    """Registry factory for ``sim``."""
    return SimulatedLeg(
        plant,
        period_s=period_s,
        initial_angle_rad=initial_angle_rad,
        torque_limit_nm=torque_limit_nm,
        stop_delay_s=stop_delay_s,
        clock=clock,
    )
