"""Fixtures of the CAN tests: emulated motors on virtual channels of their own (or in processes of their
own), stopped afterwards."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from control_core.actuators.can.driver import AkMitMotor
from control_core.actuators.can.emulated import CanEmulatedActuator, CanMotorProcessActuator
from control_core.actuators.can.emulated import create as create_emulated
from control_core.plant import PlantParams
from control_core.subject import subject_preset

PLANT: PlantParams = subject_preset("A").plant()
PERIOD_S = 0.001


@pytest.fixture
def cleanup() -> Iterator[list[AkMitMotor]]:
    made: list[AkMitMotor] = []
    yield made
    for actuator in made:
        actuator.stop()


@pytest.fixture
def emulated(cleanup: list[AkMitMotor]) -> Callable[..., CanEmulatedActuator]:
    def make(**options: Any) -> CanEmulatedActuator:
        actuator = create_emulated(plant=PLANT, period_s=PERIOD_S, motor_process=False, **options)
        cleanup.append(actuator)
        return actuator

    return make


@pytest.fixture
def in_own_process(cleanup: list[AkMitMotor]) -> Callable[..., CanMotorProcessActuator]:
    """The same, with the emulated motor in a process of its own."""

    def make(**options: Any) -> CanMotorProcessActuator:
        actuator = create_emulated(plant=PLANT, period_s=PERIOD_S, motor_process=True, **options)
        cleanup.append(actuator)
        return actuator

    return make
