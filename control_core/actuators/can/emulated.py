"""The ``can-emulated`` backend: the ``can`` driver and an emulated AK motor on a virtual bus.

:class:`CanEmulatedActuator` is the real :class:`~control_core.actuators.can.driver.AkMitMotor`
driver on a python-can ``virtual`` channel of its own, with an
:class:`~control_core.actuators.can.emulator.AkMotorEmulator` answering on it; faults are
injected through its :attr:`~CanEmulatedActuator.emulator`.
"""

from __future__ import annotations

import os

from control_core.actuators.base import ActuatorReading
from control_core.actuators.can.driver import AkMitMotor, warn_unknown_options
from control_core.actuators.can.emulator import AkMotorEmulator
from control_core.plant import PlantParams


class CanEmulatedActuator(AkMitMotor):
    """The ``can`` driver talking to its own :class:`AkMotorEmulator`.

    ``start()`` starts the emulator, ``stop()`` stops it too; :meth:`set_wearer_torque`
    goes to the emulator, which stays reachable as :attr:`emulator` for fault injection.
    """

    name = "can-emulated"

    def __init__(
        self,
        emulator: AkMotorEmulator,
        *,
        torque_limit_nm: float | None = None,
        reply_timeout_s: float = 0.0008,
        init_timeout_s: float = 0.1,
        exit_timeout_s: float = 0.02,
        late_horizon_s: float = 0.05,
        use_bus_timestamps: bool = True,
        trace_path: str | os.PathLike[str] | None = None,
    ) -> None:
        self.emulator = emulator
        super().__init__(
            interface="virtual",
            channel=emulator.channel,
            bitrate=None,
            motor_id=emulator.motor_id,
            model=emulator.model,
            torque_limit_nm=torque_limit_nm,
            reply_timeout_s=reply_timeout_s,
            init_timeout_s=init_timeout_s,
            exit_timeout_s=exit_timeout_s,
            late_horizon_s=late_horizon_s,
            reply_id=emulator.reply_id,
            use_bus_timestamps=use_bus_timestamps,
            trace_path=trace_path,
            ignore_config=True,
        )

    def set_wearer_torque(self, tau_h_nm: float) -> None:
        self.emulator.set_wearer_torque(tau_h_nm)

    def _sample_time_s(self, received_mono_s: float) -> float:
        """On a command-clocked emulator, the plant's time (each command advances it one step)."""
        step_s = self.emulator.step_per_command_s
        if step_s is None:
            return received_mono_s
        return self.emulator.frames_received * step_s

    def _start(self) -> ActuatorReading:
        self.emulator.start()
        try:
            return super()._start()
        except BaseException:
            self.emulator.stop()
            raise

    def stop(self) -> None:
        try:
            super().stop()
        finally:
            self.emulator.stop()


def create(
    *,
    plant: PlantParams,
    period_s: float = 0.001,
    initial_angle_rad: float = -1.5,
    torque_limit_nm: float | None = None,
    model: str = "AK80-9",
    motor_id: int = 1,
    plant_clock: str = "wall",
    temperature_c: float = 30.0,
    reply_timeout_s: float = 0.0008,
    init_timeout_s: float = 0.1,
    late_horizon_s: float = 0.05,
    trace_path: str | os.PathLike[str] | None = None,
    emulator_priority: int | None = 49,
    **others: object,
) -> CanEmulatedActuator:
    """Registry factory for ``can-emulated``: an emulator and the driver on its channel.

    Args:
        plant: The leg.
        period_s: Loop period; the plant step per command when ``plant_clock="command"``.
        initial_angle_rad: Starting angle.
        torque_limit_nm: Command clamp; defaults to the smaller of the model's range and
            the plant's actuator limit.
        model, motor_id: Motor model and id.
        plant_clock: ``"wall"`` (default, real time) or ``"command"`` (one ``period_s``
            per command frame, for exact comparisons with ``sim``).
        temperature_c: Reported temperature.
        reply_timeout_s, init_timeout_s, late_horizon_s, trace_path: Driver options.
        emulator_priority: SCHED_FIFO priority asked for the emulator thread (just below
            the control loop's 50), None to leave it a normal thread.
        **others: Ignored (logged).
    """
    if plant_clock not in ("wall", "command"):
        raise ValueError(f"plant_clock: must be 'wall' or 'command', got {plant_clock!r}")
    warn_unknown_options("can-emulated", others)
    emulator = AkMotorEmulator(
        plant,
        model=model,
        motor_id=motor_id,
        initial_angle_rad=initial_angle_rad,
        temperature_c=temperature_c,
        step_per_command_s=period_s if plant_clock == "command" else None,
        realtime_priority=emulator_priority,
    )
    if torque_limit_nm is None:
        torque_limit_nm = min(plant.torque_limit_nm, emulator.ranges.torque_max_nm)
    return CanEmulatedActuator(
        emulator,
        torque_limit_nm=torque_limit_nm,
        reply_timeout_s=reply_timeout_s,
        init_timeout_s=init_timeout_s,
        late_horizon_s=late_horizon_s,
        trace_path=trace_path,
    )
