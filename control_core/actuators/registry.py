"""Backends by name, imported only when chosen (hardware drivers stay unloaded otherwise).

``create_actuator("sim", plant=..., period_s=..., initial_angle_rad=...)`` returns a
ready (not yet started) :class:`~control_core.actuators.base.Actuator`. Extra keyword
options go to the backend's factory, e.g. ``interface``, ``channel``, ``bitrate``,
``motor_id``, ``model`` for ``can``.

``release_actuator(name, **options)`` makes a backend's motor safe from another process
after the process that drove it died (see ``RELEASERS``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from control_core.actuators.base import Actuator

# name -> "module:factory"; the factory has the signature of ``create_actuator`` minus name.
BACKENDS: dict[str, str] = {
    "sim": "control_core.actuators.sim:create",
    "can": "control_core.actuators.can.driver:create",
    "can-emulated": "control_core.actuators.can.emulated:create",
}

SIMULATED_BACKENDS = frozenset({"sim", "can-emulated"})
"""Backends whose leg is a model: it starts at rest at a chosen angle and takes a simulated wearer."""


# name -> "module:function(**options) -> bool" that zeroes the torque and disables the motor
# from a fresh connection. Only backends whose motor outlives the driving process have one:
# a ``sim`` or ``can-emulated`` leg dies with that process.
RELEASERS: dict[str, str] = {
    "can": "control_core.actuators.can.driver:release",
}


class UnknownBackendError(KeyError):
    """No backend is registered under that name."""


def backend_names() -> list[str]:
    """Registered backend names."""
    return sorted(BACKENDS)


def create_actuator(name: str, **options: Any) -> Actuator:
    """Build the backend registered as ``name`` with ``options``."""
    try:
        target = BACKENDS[name]
    except KeyError:
        raise UnknownBackendError(f"unknown backend {name!r}; known: {', '.join(backend_names())}") from None
    module_name, _, attr = target.partition(":")
    factory: Callable[..., Actuator] = getattr(importlib.import_module(module_name), attr)
    return factory(**options)


def release_actuator(name: str, **options: Any) -> bool | None:
    """Release the motor of backend ``name`` configured by ``options``.

    Returns:
        None when the backend needs no release, else whether the motor confirmed it.
    """
    target = RELEASERS.get(name)
    if target is None:
        return None
    module_name, _, attr = target.partition(":")
    releaser: Callable[..., bool] = getattr(importlib.import_module(module_name), attr)
    return releaser(**options)
