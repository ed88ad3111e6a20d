"""The device's bench procedures from the server: the read-only hardware check, and zeroing.

Both hold the device (:meth:`ControlService.exclusive`): they are refused while a
session runs, and a session start is refused while one of them runs. The check runs in
a thread of its own for a few seconds; its readings are polled
(:meth:`HardwareService.check_status`). Zeroing takes about a second (the motor is
silent while it stores the zero) and updates the device profile's offset.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Any

from control_core.actuators.calibration import BENCH_SUBJECT, CheckReading, hardware_check, zero_at_pose
from control_core.actuators.profile import DeviceProfile
from control_core.actuators.registry import HARDWARE_BACKENDS, create_actuator
from control_core.contract import finite_or_none
from control_core.plant import resting_angle_rad
from server.errors import ConflictError
from sessions.control.service import ControlService
from sessions.storage.values import to_db_time, utc_now
from sessions.store_roles import DeviceProfileWriter

log = logging.getLogger(__name__)


@dataclass
class CheckRun:
    """A hardware check: running or done, its readings, how it ended."""

    seconds: float
    running: bool = True
    readings: list[CheckReading] = field(default_factory=list)
    error: str = ""

    def to_dict(self, last: int = 20) -> dict[str, Any]:
        """The latest readings and the state, as JSON."""
        out: dict[str, Any] = finite_or_none(
            {
                "running": self.running,
                "seconds": self.seconds,
                "n_readings": len(self.readings),
                "latest": self.readings[-1].to_dict() if self.readings else None,
                "readings": [r.to_dict() for r in self.readings[-last:]],
                "error": self.error,
            }
        )
        return out


PROFILE_OPTIONS = {"model": "motor_model", "motor_id": "motor_id"}
"""CAN options of the command line that belong to the device profile (option -> profile field)."""


def adopt_profile_options(store: DeviceProfileWriter | None, can_options: dict[str, Any]) -> dict[str, Any]:
    """Move the motor model and id given on the command line into the device profile.

    The profile is the one place a session takes its motor from (and records); a model
    or id given to ``orthosis serve`` is written there at start-up, so the record says
    what ran. Without a writable store (read-only history) they are dropped.

    Returns:
        The remaining options: the bus's.
    """
    changes = {field: can_options[option] for option, field in PROFILE_OPTIONS.items() if option in can_options}
    rest = {k: v for k, v in can_options.items() if k not in PROFILE_OPTIONS}
    if changes and store is not None:
        profile = store.device_profile()
        if any(getattr(profile, k) != v for k, v in changes.items()):
            store.save_device_profile(profile.with_changes(**changes))
            log.info("device profile updated from the command line: %s", changes)
    return rest


class HardwareService:
    """The read-only check and zeroing of the device's motor.

    Args:
        service: The control service (its device lock, backend and store).
    """

    def __init__(self, service: ControlService) -> None:
        self.service = service
        self._check: CheckRun | None = None
        self._thread: threading.Thread | None = None

    def _backend(self) -> str:
        backend = self.service.default_backend
        if backend not in HARDWARE_BACKENDS:
            raise ConflictError(f"the {backend!r} backend has no motor: start the server with --backend can")
        roles = self.service.roles
        roles.need(roles.device_profile, "device_profile")  # the device belongs to the database's owner
        return backend

    def _actuator_options(self, profile: DeviceProfile) -> dict[str, Any]:
        plant = BENCH_SUBJECT.plant()
        options: dict[str, Any] = {"plant": plant, "initial_angle_rad": resting_angle_rad(plant)}
        options.update(profile.driver_options())
        if self.service.default_backend == "can":
            options.update(self.service.can_options)
        return options

    def _refuse_while_busy(self) -> None:
        if self.service.busy:
            raise ConflictError("a session is running: the device is in use")

    # -- the check --------------------------------------------------------------------

    def start_check(self, seconds: float) -> dict[str, Any]:
        """Start the read-only check (enable with zero torque, read, disable) in the background."""
        backend = self._backend()
        self._refuse_while_busy()
        actuator = create_actuator(backend, **self._actuator_options(self.service.device_profile()))
        run = CheckRun(seconds)
        ready = threading.Event()

        def work() -> None:
            try:
                with self.service.exclusive("a hardware check"):
                    ready.set()
                    hardware_check(actuator, seconds, on_reading=run.readings.append)
            except Exception as exc:
                run.error = str(exc)
            finally:
                ready.set()
                run.running = False

        if self._check is not None and self._check.running:
            raise ConflictError("a hardware check is running already")
        self._check = run
        self._thread = threading.Thread(target=work, name="hardware-check", daemon=True)
        self._thread.start()
        ready.wait(5.0)
        if run.error:
            raise ConflictError(run.error)
        return run.to_dict()

    def check_status(self) -> dict[str, Any]:
        """The last check's state and latest readings."""
        if self._check is None:
            return {"running": False, "n_readings": 0, "latest": None, "readings": [], "error": "", "seconds": 0.0}
        return self._check.to_dict()

    # -- zeroing ----------------------------------------------------------------------

    def zero(self, pose_rad: float) -> dict[str, Any]:
        """Zero the motor with the leg held at ``pose_rad``; store the new offset in the profile."""
        backend = self._backend()
        self._refuse_while_busy()
        roles = self.service.roles
        store = roles.need(roles.device_profile, "device_profile")
        profile = self.service.device_profile()
        with self.service.exclusive("zeroing the motor"):
            actuator = create_actuator(backend, **self._actuator_options(profile))
            angle = zero_at_pose(actuator, pose_rad)
        saved = store.save_device_profile(
            profile.with_changes(angle_offset_rad=pose_rad, zeroed_at=to_db_time(utc_now()))
        )
        return {"profile": saved.to_dict(), "angle_rad": angle}
