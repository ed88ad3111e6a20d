"""Backends by name, imported only when chosen (hardware drivers stay unloaded otherwise).

Each backend is a module with:

- ``create(**options) -> Actuator``: a ready (not yet started) actuator; ``options``
  include the loop's generic ``plant``, ``period_s`` and ``initial_angle_rad`` and the
  backend's own (for ``can``: ``interface``, ``channel``, ``bitrate``, ``motor_id``,
  ``model``, ``firmware``, the calibration...);
- ``torque_capacity_nm(**options) -> float``: the largest joint torque it can deliver;
- optionally ``release(**options) -> bool``: make its motor safe from another process
  after the process that drove it died (only backends whose motor outlives that
  process have one: a ``sim`` or ``can-emulated`` leg dies with it).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType
from typing import Any

from control_core.actuators.base import Actuator

BACKENDS: dict[str, str] = {
    "sim": "control_core.actuators.sim",
    "can": "control_core.actuators.can.backend",
    "can-emulated": "control_core.actuators.can.emulated",
}
"""Backend name -> module."""

SIMULATED_BACKENDS = frozenset({"sim", "can-emulated"})
"""Backends whose leg is a model: it starts at rest at a chosen angle and takes a simulated wearer."""

HARDWARE_BACKENDS = frozenset({"can", "can-emulated"})
"""Backends with a motor to calibrate and check (``can-emulated``: an emulated one)."""


class UnknownBackendError(KeyError):
    """No backend is registered under that name."""


def backend_names() -> list[str]:
    """Registered backend names."""
    return sorted(BACKENDS)


def _module(name: str) -> ModuleType:
    try:
        target = BACKENDS[name]
    except KeyError:
        raise UnknownBackendError(f"unknown backend {name!r}; known: {', '.join(backend_names())}") from None
    return importlib.import_module(target)


def create_actuator(name: str, **options: Any) -> Actuator:
    """Build the backend registered as ``name`` with ``options``."""
    factory: Callable[..., Actuator] = _module(name).create
    return factory(**options)


def torque_capacity_nm(name: str, **options: Any) -> float:
    """The largest joint torque backend ``name`` configured by ``options`` can deliver."""
    capacity: Callable[..., float] = _module(name).torque_capacity_nm
    return capacity(**options)


def release_actuator(name: str, **options: Any) -> bool | None:
    """Release the motor of backend ``name`` configured by ``options``.

    Returns:
        None when the backend needs no release, else whether the motor confirmed it.
    """
    releaser: Callable[..., bool] | None = getattr(_module(name), "release", None)
    if releaser is None:
        return None
    return releaser(**options)
