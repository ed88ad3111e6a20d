"""The ``can-emulated`` backend: the ``can`` driver and an emulated AK motor on a virtual bus.

:class:`CanEmulatedActuator` is the real :class:`~control_core.actuators.can.driver.AkMitMotor`
driver on a python-can ``virtual`` channel of its own, with an
:class:`~control_core.actuators.can.emulator.AkMotorEmulator` answering on it; faults are
injected through ``emulator.faults``. The driver takes the device profile (model,
firmware table, calibration) like the ``can`` backend; the emulator's mount, firmware
and drive are its own (``mount_*`` and ``emulated_*`` options), matching the profile's
defaults unless a test says otherwise. With ``motor_process=True`` the emulator runs in a
process of its own (:class:`CanMotorProcessActuator`,
:mod:`~control_core.actuators.can.motor_process`), as the server's sessions run it.
"""

from __future__ import annotations

import os
from typing import Any, Literal, Protocol, overload

from control_core.actuators.base import ActuatorReading
from control_core.actuators.can.backend import torque_capacity_nm, warn_unknown_options
from control_core.actuators.can.codec import CURRENT_FIRMWARE
from control_core.actuators.can.driver import AkMitMotor
from control_core.actuators.can.emulator import AkMotorEmulator
from control_core.actuators.can.motor_process import MotorProcess
from control_core.contract import PERIOD_S
from control_core.plant import PlantParams

__all__ = ["CanEmulatedActuator", "CanMotorProcessActuator", "create", "torque_capacity_nm"]


class _EmulatedMotor(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...
    def set_wearer_torque(self, tau_h_nm: float) -> None: ...


class _DriverAndMotor(AkMitMotor):
    """The ``can`` driver with its emulated motor: ``start()`` starts the motor, ``stop()``
    stops it too, and :meth:`set_wearer_torque` goes to it."""

    name = "can-emulated"
    _motor: _EmulatedMotor

    def set_wearer_torque(self, tau_h_nm: float) -> None:
        self._motor.set_wearer_torque(tau_h_nm)

    def _start(self) -> ActuatorReading:
        self._motor.start()
        try:
            return super()._start()
        except BaseException:
            self._motor.stop()
            raise

    def stop(self) -> None:
        try:
            super().stop()
        finally:
            self._motor.stop()


class CanEmulatedActuator(_DriverAndMotor):
    """The ``can`` driver talking to its own :class:`AkMotorEmulator` in this process.

    The emulator stays reachable as :attr:`emulator` (its state, frame log and faults).
    Other keywords are the driver's (calibration, timeouts, trace).
    """

    def __init__(self, emulator: AkMotorEmulator, **driver: Any) -> None:
        self.emulator = self._motor = emulator
        driver.setdefault("model", emulator.model)
        # The frame keeps the stamp the driver took as it sent it, as a bus adapter's
        # hardware stamp would: the emulated motor samples at that instant.
        options = {"preserve_timestamps": True, **(driver.pop("bus_options", None) or {})}
        super().__init__(
            bus_options=options,
            interface="virtual",
            channel=emulator.channel,
            bitrate=None,
            motor_id=emulator.motor_id,
            reply_id=emulator.reply_id,
            ignore_config=True,
            **driver,
        )

    @property
    def samples_on_wall_clock(self) -> bool:  # type: ignore[override]
        """A command-clocked emulator samples on its plant's clock, like ``sim``."""
        return self.emulator.step_per_command_s is None

    def _sample_time_s(self, sent_mono_s: float) -> float:
        """On a command-clocked emulator, the plant's time (each command advances it one step)."""
        step_s = self.emulator.step_per_command_s
        if step_s is None:
            return sent_mono_s
        return self.emulator.frames_received * step_s


class CanMotorProcessActuator(_DriverAndMotor):
    """The ``can`` driver talking to an emulated motor in a process of its own
    (:class:`~control_core.actuators.can.motor_process.MotorProcess`, as :attr:`emulator`:
    faults reach it, its state is not read back), over the socket bus."""

    def __init__(self, emulator: MotorProcess, **driver: Any) -> None:
        self.emulator = self._motor = emulator
        driver.setdefault("model", emulator.model)
        driver.pop("bus_options", None)  # the socket bus has none; it keeps the timestamps
        super().__init__(bus=emulator.bus, motor_id=emulator.motor_id, reply_id=emulator.reply_id, **driver)


_DRIVER_KEYWORDS = (
    "firmware",
    "angle_offset_rad",
    "direction",
    "torque_scale",
    "reply_timeout_s",
    "init_timeout_s",
    "exit_timeout_s",
    "zero_timeout_s",
    "late_horizon_s",
    "use_bus_timestamps",
)


@overload
def create(*, plant: PlantParams, motor_process: Literal[True], **options: Any) -> CanMotorProcessActuator: ...
@overload
def create(*, plant: PlantParams, motor_process: Literal[False] = False, **options: Any) -> CanEmulatedActuator: ...


def create(
    *,
    plant: PlantParams,
    period_s: float = PERIOD_S,
    initial_angle_rad: float = -1.5,
    torque_limit_nm: float | None = None,
    model: str = "AK80-9",
    motor_id: int = 1,
    plant_clock: str = "wall",
    temperature_c: float = 30.0,
    trace_path: str | os.PathLike[str] | None = None,
    emulator_priority: int | None = 49,
    emulated_firmware: str | None = None,
    mount_direction: int | None = None,
    mount_offset_rad: float | None = None,
    emulated_torque_scale: float | None = None,
    zero_silence_s: float = 1.0,
    motor_process: bool = False,
    **others: Any,
) -> CanEmulatedActuator | CanMotorProcessActuator:
    """Registry factory for ``can-emulated``: an emulator and the driver on its channel.

    Args:
        plant: The leg.
        period_s: Loop period; the plant step per command when ``plant_clock="command"``.
        initial_angle_rad: Starting angle.
        torque_limit_nm: Joint torque clamp; the smaller of this (the plant's actuator
            limit when None) and the motor's capacity at the joint.
        model, motor_id: Motor model and id.
        plant_clock: ``"wall"`` (default, real time) or ``"command"`` (one ``period_s``
            per command frame, for exact comparisons with ``sim``).
        temperature_c: Reported temperature.
        trace_path: Write the session's CAN trace there.
        emulator_priority: SCHED_FIFO priority asked for the emulator thread (just below
            the control loop's 50), None to leave it a normal thread.
        emulated_firmware, mount_direction, mount_offset_rad, emulated_torque_scale: The
            emulated motor's own firmware table, mount and drive; by default those of the
            driver's profile (``firmware``, ``direction``, ``angle_offset_rad``,
            ``torque_scale``), so the profile is right.
        zero_silence_s: How long the emulated motor is silent after set-zero.
        motor_process: Run the emulated motor in a process of its own
            (:mod:`~control_core.actuators.can.motor_process`, wall clock only; faults
            through ``emulator.faults`` still reach it, its state is not read back), as a
            real motor has its own processor. The server's sessions do; the default keeps
            it in this process, where tests read its state and inject faults at once.
        **others: The driver's keywords (see :data:`_DRIVER_KEYWORDS`); anything else is
            logged and ignored.
    """
    if plant_clock not in ("wall", "command"):
        raise ValueError(f"plant_clock: must be 'wall' or 'command', got {plant_clock!r}")
    driver = {k: v for k, v in others.items() if k in _DRIVER_KEYWORDS}
    warn_unknown_options("can-emulated", {k: v for k, v in others.items() if k not in _DRIVER_KEYWORDS})
    if motor_process and plant_clock == "command":
        raise ValueError("motor_process: a command-clocked plant runs in the loop's process (plant_clock='wall')")
    emulator = (MotorProcess if motor_process else AkMotorEmulator)(
        plant,
        model=model,
        firmware=emulated_firmware or driver.get("firmware", CURRENT_FIRMWARE),
        mount_direction=mount_direction if mount_direction is not None else driver.get("direction", 1),
        mount_offset_rad=mount_offset_rad if mount_offset_rad is not None else driver.get("angle_offset_rad", 0.0),
        torque_scale=emulated_torque_scale if emulated_torque_scale is not None else driver.get("torque_scale", 1.0),
        zero_silence_s=zero_silence_s,
        motor_id=motor_id,
        initial_angle_rad=initial_angle_rad,
        temperature_c=temperature_c,
        step_per_command_s=period_s if plant_clock == "command" else None,
        realtime_priority=emulator_priority,
    )
    capacity = torque_capacity_nm(model=model, **driver)
    wanted = plant.torque_limit_nm if torque_limit_nm is None else torque_limit_nm
    limits = {"model": model, "torque_limit_nm": min(wanted, capacity), "trace_path": trace_path}
    if isinstance(emulator, MotorProcess):
        return CanMotorProcessActuator(emulator, **limits, **driver)
    return CanEmulatedActuator(emulator, **limits, **driver)
