"""The ``sim`` backend with a releaser that records its calls (for the motor-release tests).

A ``sim`` leg dies with its process, so ``sim`` has no releaser; tests that check when the
parent releases a dead control process's motor put this module in its place in
``control_core.actuators.registry.BACKENDS`` (the control process itself still builds
the real ``sim`` leg: it resolves the backend in an interpreter of its own).
"""

from __future__ import annotations

from typing import Any

from control_core.actuators.sim import create, torque_capacity_nm
from tests.support.runtime import RELEASES

__all__ = ["create", "release", "torque_capacity_nm"]


def release(**options: Any) -> bool:
    """Record the options the parent released the motor with."""
    RELEASES.append(options)
    return True
