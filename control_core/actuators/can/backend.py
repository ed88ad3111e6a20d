"""The ``can`` backend as the registry sees it: build the driver, release a motor, its torque capacity.

Options are :class:`~control_core.actuators.can.driver.AkMitMotor`'s keywords (the bus in
python-can's names, the motor, the device profile's calibration); the loop's generic
options (``plant``, ``period_s``, ``initial_angle_rad``) are taken or ignored; any other
unknown option is logged and ignored.
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Mapping
from typing import Any

from control_core.actuators.can.codec import CURRENT_FIRMWARE, motor_ranges
from control_core.actuators.can.driver import AkMitMotor
from control_core.plant import PlantParams

_log = logging.getLogger(__name__)

_GENERIC_OPTIONS = frozenset({"period_s", "initial_angle_rad"})
_DRIVER_OPTIONS = frozenset(inspect.signature(AkMitMotor.__init__).parameters) - {"self"}
"""Keyword options of the driver, passed on by :func:`create`."""


def warn_unknown_options(backend: str, options: Mapping[str, object]) -> None:
    """Log the options a registry factory ignores (except the loop's generic ones)."""
    unknown = sorted(set(options) - _GENERIC_OPTIONS)
    if unknown:
        _log.warning("%s backend: ignoring unknown options %s", backend, ", ".join(unknown))


def torque_capacity_nm(
    *, model: str = "AK80-9", firmware: str = CURRENT_FIRMWARE, torque_scale: float = 1.0, **_: object
) -> float:
    """The largest joint torque the motor can be commanded: ``torque_scale`` x its range."""
    return torque_scale * motor_ranges(model, firmware).torque_max_nm


def create(*, plant: PlantParams | None = None, torque_limit_nm: float | None = None, **options: Any) -> AkMitMotor:
    """Registry factory for ``can``.

    The torque limit is the smaller of the motor's capacity at the joint and the one
    asked for (the plant's actuator limit when none is).
    """
    driver = {name: value for name, value in options.items() if name in _DRIVER_OPTIONS}
    warn_unknown_options("can", {name: value for name, value in options.items() if name not in _DRIVER_OPTIONS})
    capacity = torque_capacity_nm(**driver)
    wanted = torque_limit_nm if torque_limit_nm is not None else (plant.torque_limit_nm if plant else capacity)
    return AkMitMotor(torque_limit_nm=min(wanted, capacity), **driver)


def release(**options: Any) -> bool:
    """Registry releaser for ``can``: :meth:`AkMitMotor.release` on the bus ``options`` name.

    ``options`` are those the session's :func:`create` was given; a ``trace_path`` is
    left out so the session's trace file is kept as the session wrote it. Never raises.
    """
    try:
        driver = create(**{name: value for name, value in options.items() if name != "trace_path"})
    except Exception:
        _log.exception("can: cannot build the driver to release the motor")
        return False
    return driver.release()
