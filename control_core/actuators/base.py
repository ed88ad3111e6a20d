"""The actuator interface every backend implements.

A backend owns one joint motor (or a model of one). The control loop is its only user:
it calls :meth:`Actuator.start` once, then :meth:`Actuator.read` and
:meth:`Actuator.write` once per tick, and :meth:`Actuator.stop` at the end. ``stop`` is
safe to call twice and from ``__exit__`` after an error.

The public methods do the common work (state checks, torque clamping to the configured
limit) and call the ``_start`` / ``_read`` / ``_write`` / ``_stop`` hooks a backend
provides, in the style of python-can's ``BusABC``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from types import TracebackType
from typing import Self


class ActuatorError(Exception):
    """Base of every error an actuator raises."""


class ActuatorInitError(ActuatorError):
    """The actuator could not be opened or put in its active mode."""


class ActuatorOperationError(ActuatorError):
    """A read or write failed (bus error, malformed reply, motor fault)."""


class ActuatorTimeoutError(ActuatorError):
    """No reply arrived within the allowed time."""


@dataclass(frozen=True, slots=True)
class ActuatorReading:
    """One feedback sample from the actuator.

    Attributes:
        angle_rad: Joint angle as measured by the actuator's encoder.
        velocity_rad_s: Joint velocity as reported (or derived) by the actuator.
        torque_nm: The actuator's own torque estimate (motor current times constant),
            or the last commanded torque for backends without one.
        timestamp_s: ``time.monotonic()`` when the reading was taken or received.
        fresh: False when no new feedback arrived since the previous read (the values
            are the last known ones).
        temperature_c: Motor temperature, NaN when the backend has no sensor.
        error_code: Motor error code, 0 when none (named by the backend's ``fault_name``).
        sample_time_s: When the sample was taken, on the actuator's own clock: the
            difference between two readings is the time between their samples (the
            plant's time for a simulated leg; for a CAN motor, when the command it answers
            was sent).
            None when unknown (the loop then counts periods).
    """

    angle_rad: float
    velocity_rad_s: float
    torque_nm: float
    timestamp_s: float
    fresh: bool = True
    temperature_c: float = math.nan
    error_code: int = 0
    sample_time_s: float | None = None


class Actuator(ABC):
    """A joint motor driven in torque mode.

    Args:
        torque_limit_nm: Largest torque magnitude ever written. Every command is clamped
            to it here, whatever the caller computed.

    Concurrency: not thread-safe; one thread (the control loop) uses an actuator.
    """

    name: str = "abstract"
    samples_on_wall_clock: bool = False
    """True when ``sample_time_s`` is the wall-clock time a sample was taken (a motor that
    samples as a command arrives); False when the backend samples once per command on
    its own clock (a simulated plant). See :mod:`control_core.runtime.sample_clock`."""

    def __init__(self, *, torque_limit_nm: float) -> None:
        if not (math.isfinite(torque_limit_nm) and torque_limit_nm > 0):
            raise ValueError(f"torque_limit_nm: must be a positive finite number, got {torque_limit_nm!r}")
        self.torque_limit_nm = float(torque_limit_nm)
        self._started = False
        self._stopped = False
        self.last_command_nm = 0.0

    @property
    def active(self) -> bool:
        """True between a successful ``start`` and ``stop``."""
        return self._started and not self._stopped

    def start(self) -> ActuatorReading:
        """Open the device, enter the active (torque) mode and return a first reading."""
        if self._started:
            raise ActuatorInitError(f"{self.name}: already started")
        reading = self._start()
        self._started = True
        return reading

    def read(self) -> ActuatorReading:
        """Return the latest feedback. Never blocks longer than the backend's timeout."""
        return self._read()

    def write(self, torque_nm: float) -> float:
        """Command a torque, clamped to the limit; a non-finite value commands zero.

        Returns:
            The torque actually sent.
        """
        if not math.isfinite(torque_nm):
            torque_nm = 0.0
        limit = self.torque_limit_nm
        sent = limit if torque_nm > limit else (-limit if torque_nm < -limit else torque_nm)
        if self.active:
            self._write(sent)
        self.last_command_nm = sent
        return sent

    def fault_name(self, code: int) -> str:
        """The name of an error code this backend reports in ``ActuatorReading.error_code``."""
        return f"code {code}"

    def set_wearer_torque(self, tau_h_nm: float) -> None:
        """Set the simulated wearer's torque acting on the joint (simulated legs only).

        Real hardware ignores it: there the wearer is real.
        """
        return None

    def stop(self) -> None:
        """Command zero torque and leave the active mode. Safe to call twice."""
        if self._stopped:
            return
        self._stopped = True
        if self._started:
            self._stop()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    @abstractmethod
    def _start(self) -> ActuatorReading: ...

    @abstractmethod
    def _read(self) -> ActuatorReading: ...

    @abstractmethod
    def _write(self, torque_nm: float) -> None: ...

    @abstractmethod
    def _stop(self) -> None: ...
