"""The ``can`` backend's actuator: a T-Motor AK-series motor in MIT mode, driven in torque.

:class:`AkMitMotor` enables the motor (enter motor mode), sends one torque command per
``write()`` (kp = kd = 0, the torque as feed-forward) and reads the reply to it with
``read()``, through a :class:`~control_core.actuators.can.link.MitLink` (the bus, reply
matching and the trace). ``stop()`` commands zero torque and disables the motor.

**Calibration** (the device profile): the joint is not the motor. The driver converts

- angle: ``q = direction * p_motor + angle_offset_rad`` (``angle_offset_rad`` is the
  knee's angle where the motor reads zero; ``direction`` is +1 or -1: a left and a right
  orthosis mirror each other);
- velocity: ``q' = direction * v_motor``;
- torque: joint torque ``= direction * torque_scale * t_field`` (the drive between the
  motor's torque field and the joint; the command sent is the inverse), so the torque
  limit is at most ``torque_scale`` times the model's range.

**Zeroing** (:meth:`AkMitMotor.set_zero`) is a deliberate calibration step with the leg at
a known pose: the motor stays silent while it stores the zero (about 1 s on the AK
firmware), so the driver waits up to ``zero_timeout_s`` for its answer; the pose becomes
the new ``angle_offset_rad``.

**Angle resolution.** The reply's 16-bit angle is refined inside its quantisation cell
with the motor's velocity (:mod:`~control_core.actuators.can.position_cell`): the laws
difference the angle, and raw one-step jumps would reach the torque as ripple.

Concurrency: like every actuator, one thread uses it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Mapping
from typing import Any

import can

from control_core.actuators.base import (
    Actuator,
    ActuatorError,
    ActuatorInitError,
    ActuatorOperationError,
    ActuatorReading,
    ActuatorTimeoutError,
)
from control_core.actuators.can.codec import (
    CURRENT_FIRMWARE,
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    P_BITS,
    SET_ZERO,
    V_BITS,
    MotorRanges,
    error_name,
    motor_ranges,
    pack_command,
    quantum,
)
from control_core.actuators.can.link import Answer, MitLink
from control_core.actuators.can.position_cell import refine_angle
from control_core.validation import require_finite, require_positive

_log = logging.getLogger(__name__)
_NO_CELL = (math.nan, 0.0, 0.0)


class AkMitMotor(Actuator):
    """A T-Motor AK-series motor in MIT mode on a joint, driven in torque.

    Args:
        interface: python-can interface name (``"socketcan"``, ``"pcan"``, ``"virtual"``...);
            None lets python-can read it from its configuration.
        channel: python-can channel (``"can0"``, ``"PCAN_USBBUS1"``...).
        bitrate: Bus bitrate in bit/s; None leaves it to the interface's configuration.
        motor_id: The motor's CAN id, 1..255.
        model: A key of :data:`~control_core.actuators.can.codec.MOTOR_TABLES`.
        firmware: The firmware's range table (``"current"``, or e.g. ``"V1.1"``).
        angle_offset_rad: Joint angle where the motor reads zero.
        direction: +1 or -1, the motor's direction on the joint.
        torque_scale: Joint torque per unit of the motor's torque field.
        torque_limit_nm: Joint torque clamp; at most ``torque_scale`` x the model's range
            (the default).
        reply_timeout_s: Longest ``read()`` waits for the reply to the last command.
        init_timeout_s: Longest ``start()`` waits for the reply to enter-motor-mode.
        exit_timeout_s: Longest ``stop()`` waits for the reply to the exit frame.
        zero_timeout_s: Longest :meth:`set_zero` waits for the motor to answer.
        late_horizon_s, reply_id, use_bus_timestamps, timestamp_tolerance_s, trace_path,
        bus, ignore_config, bus_options: See :class:`MitLink`.
    """

    name = "can"
    samples_on_wall_clock = True

    def __init__(
        self,
        *,
        interface: str | None = None,
        channel: str | int | None = None,
        bitrate: int | None = None,
        motor_id: int = 1,
        model: str = "AK80-9",
        firmware: str = CURRENT_FIRMWARE,
        angle_offset_rad: float = 0.0,
        direction: int = 1,
        torque_scale: float = 1.0,
        torque_limit_nm: float | None = None,
        reply_timeout_s: float = 0.0008,
        init_timeout_s: float = 0.1,
        exit_timeout_s: float = 0.02,
        zero_timeout_s: float = 1.5,
        late_horizon_s: float = 0.05,
        reply_id: int | None = 0,
        use_bus_timestamps: bool = True,
        timestamp_tolerance_s: float = 0.0001,
        trace_path: str | os.PathLike[str] | None = None,
        bus: can.BusABC | None = None,
        ignore_config: bool = False,
        bus_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.ranges: MotorRanges = motor_ranges(model, firmware)
        require_finite("angle_offset_rad", angle_offset_rad)
        require_positive("torque_scale", torque_scale)
        if direction not in (1, -1):
            raise ValueError(f"direction: must be +1 or -1, got {direction!r}")
        capacity_nm = torque_scale * self.ranges.torque_max_nm
        super().__init__(torque_limit_nm=capacity_nm if torque_limit_nm is None else torque_limit_nm)
        if self.torque_limit_nm > capacity_nm + 1e-9:
            raise ValueError(
                f"torque_limit_nm: {self.torque_limit_nm} exceeds the {model}'s {capacity_nm:g} N m at the joint"
            )
        for name, value in (("reply", reply_timeout_s), ("init", init_timeout_s), ("exit", exit_timeout_s)):
            require_positive(f"{name}_timeout_s", value)
        require_positive("zero_timeout_s", zero_timeout_s)
        self.model, self.firmware, self.motor_id = model, firmware, motor_id
        self.angle_offset_rad = angle_offset_rad
        self.direction = direction
        self.torque_scale = torque_scale
        self.reply_timeout_s = reply_timeout_s
        self.init_timeout_s = init_timeout_s
        self.exit_timeout_s = exit_timeout_s
        self.zero_timeout_s = zero_timeout_s
        self.link = MitLink(
            self.ranges,
            motor_id,
            interface=interface,
            channel=channel,
            bitrate=bitrate,
            ignore_config=ignore_config,
            bus_options=bus_options,
            bus=bus,
            reply_id=reply_id,
            use_bus_timestamps=use_bus_timestamps,
            timestamp_tolerance_s=timestamp_tolerance_s,
            late_horizon_s=late_horizon_s,
            trace_path=trace_path,
        )
        self._last_reading = ActuatorReading(0.0, 0.0, 0.0, 0.0, fresh=False)
        self._position_step_rad = quantum(self.ranges.p_min_rad, self.ranges.p_max_rad, P_BITS)
        self._velocity_step_rad_s = quantum(self.ranges.v_min_rad_s, self.ranges.v_max_rad_s, V_BITS)
        self._cell = _NO_CELL
        """The last motor-side (angle estimate, velocity, sample time), see ``position_cell``."""
        self.last_reply_seq: int | None = None
        """Sequence number of the frame the latest fresh reading answers."""
        self.exit_confirmed = False
        """True once the motor answered the exit-motor-mode frame in ``stop()``."""

    # -- counters ---------------------------------------------------------------------

    @property
    def replies_ok(self) -> int:
        """Replies that answered their command within its window."""
        return self.link.counters()["replies_ok"]

    @property
    def replies_late(self) -> int:
        """Replies that came after their command's window closed (or matched nothing)."""
        return self.link.counters()["replies_late"]

    @property
    def replies_missing(self) -> int:
        """Command windows that ended without a usable reply."""
        return self.link.counters()["replies_missing"]

    @property
    def malformed_frames(self) -> int:
        """Frames on the reply id that did not decode."""
        return self.link.malformed_frames

    @property
    def frames_sent(self) -> int:
        """Frames sent since construction (the next frame's sequence number)."""
        return self.link.frames_sent

    def counters(self) -> dict[str, int]:
        """All counters, for status snapshots."""
        return self.link.counters()

    # -- Actuator hooks -----------------------------------------------------------------

    def fault_name(self, code: int) -> str:
        """The AK-series name of an error code (see ``codec.ERROR_CODE_NAMES``)."""
        return error_name(code)

    def _start(self) -> ActuatorReading:
        self._cell = _NO_CELL
        try:
            self.link.open()
            self.link.send(ENTER_MOTOR_MODE)
            reading = self._exchange(self.init_timeout_s)
        except ActuatorError as exc:
            self.link.close()
            raise ActuatorInitError(f"{self.name}: motor {self.motor_id}: {exc}") from exc
        if not reading.fresh:
            self.link.close()
            raise ActuatorInitError(
                f"{self.name}: motor {self.motor_id} did not answer enter-motor-mode within {self.init_timeout_s} s"
            )
        return reading

    def _read(self) -> ActuatorReading:
        if not self.link.is_open:
            return dataclasses.replace(self._last_reading, fresh=False)
        return self._exchange(self.reply_timeout_s)

    def _write(self, torque_nm: float) -> None:
        self.link.send(self._torque_command(torque_nm))

    def _torque_command(self, torque_nm: float) -> bytes:
        """The command frame that makes the joint torque ``torque_nm``."""
        return pack_command(self.ranges, 0.0, 0.0, 0.0, 0.0, self.direction * torque_nm / self.torque_scale)

    def _stop(self) -> None:
        self.last_command_nm = 0.0
        try:
            if self.link.is_open:
                self.link.send(self._torque_command(0.0))
                self._exchange(self.reply_timeout_s)
                self.link.send(EXIT_MOTOR_MODE)
                self.exit_confirmed = self._exchange(self.exit_timeout_s).fresh
        except Exception:  # stop must not raise: the bus may already be dead
            _log.warning("%s: motor %d: stop could not reach the motor", self.name, self.motor_id, exc_info=True)
        finally:
            self.link.close()

    # -- without a session ------------------------------------------------------------

    def release(self, *, attempts: int = 3, timeout_s: float = 0.2) -> bool:
        """Zero the torque and take the motor out of motor mode, without a session.

        For a process other than the one that drove the motor, once that one has died:
        the firmware keeps applying the last command until it is told otherwise. On a bus
        of its own, up to ``attempts`` times until the motor answers the exit frame:
        a zero-torque command (its reply awaited up to ``timeout_s``, so it cannot be
        taken for the exit frame's), then exit motor mode (reply awaited up to
        ``timeout_s``). The exit frame is sent even when the zero-torque command could
        not be. The bus is closed at the end. Never raises.

        Returns:
            True when the motor answered the exit frame.
        """
        if self.active:
            _log.error("%s: motor %d: release() is for a motor this driver has not started", self.name, self.motor_id)
            return False
        try:
            self.link.open()
        except ActuatorInitError:
            _log.warning("%s: motor %d: cannot open the bus to release it", self.name, self.motor_id, exc_info=True)
            return False
        self.last_command_nm = 0.0
        self.exit_confirmed = False
        try:
            for _attempt in range(attempts):
                for frame in (self._torque_command(0.0), EXIT_MOTOR_MODE):
                    try:
                        self.link.send(frame)
                        answered = self._exchange(timeout_s).fresh
                    except Exception:
                        _log.warning("%s: motor %d: release frame failed", self.name, self.motor_id, exc_info=True)
                        answered = False
                    if frame == EXIT_MOTOR_MODE and answered:
                        self.exit_confirmed = True
                        return True
            return False
        finally:
            self.link.close()

    def set_zero(self, pose_rad: float = 0.0) -> ActuatorReading:
        """Make the motor read zero here, with the leg held at the known joint angle ``pose_rad``.

        The motor is silent while it stores the zero; its answer is awaited up to
        ``zero_timeout_s``. Afterwards ``angle_offset_rad`` is ``pose_rad``, so the
        returned reading (and every later one) gives the joint angle.

        Raises:
            ActuatorOperationError: The actuator is not active or the bus failed.
            ActuatorTimeoutError: No answer within ``zero_timeout_s``.
        """
        require_finite("pose_rad", pose_rad)
        if not self.active:
            raise ActuatorOperationError(f"{self.name}: set_zero needs an active actuator")
        self.link.send(SET_ZERO)
        answer = self.link.exchange(self.zero_timeout_s)
        if answer is None:
            raise ActuatorTimeoutError(f"{self.name}: no answer to set-zero within {self.zero_timeout_s} s")
        self.angle_offset_rad = pose_rad
        self._cell = _NO_CELL
        return self._reading(answer)

    # -- readings -----------------------------------------------------------------------

    def _exchange(self, timeout_s: float) -> ActuatorReading:
        answer = self.link.exchange(timeout_s)
        if answer is None:
            return dataclasses.replace(self._last_reading, fresh=False)
        return self._reading(answer)

    def _sample_time_s(self, sent_mono_s: float) -> float:
        """When the motor took the sample of a reply: when the command it answers was sent.

        The motor samples its encoder as it handles a command, a fixed fraction of a
        millisecond after the command left; the reply's reception time adds the jitter
        of the way back (the host's scheduling, the adapter), which would turn into
        derivative noise.
        """
        return sent_mono_s

    def _reading(self, answer: Answer) -> ActuatorReading:
        """The joint's reading from a motor reply (calibration applied)."""
        pending, arrival = answer
        reply = arrival.reply
        assert reply is not None
        d = self.direction
        sample_s = self._sample_time_s(pending.sent_mono_s)
        last_angle, last_velocity, last_sample_s = self._cell
        motor_rad = refine_angle(
            last_angle,
            last_velocity,
            reply.position_rad,
            reply.velocity_rad_s,
            sample_s - last_sample_s,
            self._position_step_rad,
            self._velocity_step_rad_s,
        )
        self._cell = (motor_rad, reply.velocity_rad_s, sample_s)
        reading = ActuatorReading(
            angle_rad=d * motor_rad + self.angle_offset_rad,
            velocity_rad_s=d * reply.velocity_rad_s,
            torque_nm=d * self.torque_scale * reply.torque_nm,
            timestamp_s=arrival.received_mono_s,
            fresh=True,
            temperature_c=reply.temperature_c,
            error_code=reply.error_code,
            sample_time_s=sample_s,
        )
        self._last_reading = reading
        self.last_reply_seq = pending.seq
        return reading
