"""The subject bounds: every corner either is refused or gives a simulated leg that stays bounded.

The corners combine the extremes of every field that changes the plant's dynamics
(inertia, gravity torque, friction, stiffness). A corner the stability check refuses
must be refused with the inertia named; a corner it accepts must survive the hardest
drive the actuator can give (full torque, reversing every 50 ms) for 2 s with a finite,
bounded state.
"""

from __future__ import annotations

import itertools
import math

import pytest

from control_core.plant import PlantState, plant_step
from control_core.subject import SUBJECT_FIELD_RANGES, SubjectParams
from control_core.validation import ParameterError

CORNER_FIELDS = (
    "inertia_override_kgm2",
    "gravity_torque_override_nm",
    "coulomb_nm",
    "viscous_nm_s_rad",
    "stiffness_nm_rad",
)


def _corners() -> list[dict[str, float]]:
    values = [SUBJECT_FIELD_RANGES[name] for name in CORNER_FIELDS]
    return [dict(zip(CORNER_FIELDS, combo, strict=True)) for combo in itertools.product(*values)]


def _drive(subject: SubjectParams, seconds: float = 2.0) -> PlantState:
    plant = subject.plant()
    state = PlantState(-1.5, 0.0)
    limit = subject.torque_limit_nm
    for tick in range(round(seconds * 1000)):
        torque = limit if (tick // 50) % 2 == 0 else -limit
        state = plant_step(plant, state, torque, 0.0, 0.001, 4)
        assert math.isfinite(state.angle_rad) and math.isfinite(state.velocity_rad_s), tick
    return state


@pytest.mark.parametrize("corner", _corners(), ids=lambda c: "-".join(f"{v:g}" for v in c.values()))
def test_every_corner_is_refused_or_stays_bounded(corner: dict[str, float]) -> None:
    try:
        subject = SubjectParams(code="X", body_mass_kg=70.0, height_m=1.75, torque_limit_nm=100.0, **corner)
    except ParameterError as exc:
        assert exc.field == "inertia_override_kgm2"
        assert "at least" in exc.reason
        return
    state = _drive(subject)
    # Full torque on the lightest leg for 50 ms reaches at most 100 N m * 0.05 s / 0.02 kg m^2.
    assert abs(state.velocity_rad_s) <= 250.0


def test_the_corners_hold_both_kinds() -> None:
    refused = 0
    for corner in _corners():
        try:
            SubjectParams(code="X", body_mass_kg=70.0, height_m=1.75, **corner)
        except ParameterError:
            refused += 1
    assert 0 < refused < len(_corners())


def test_the_lightest_derived_leg_with_the_most_friction_is_refused() -> None:
    # A 10 kg, 0.8 m subject has J = 0.013 kg m^2; with 3 N m of Coulomb friction
    # (slope A / eps = 150 N m s/rad at rest) a 0.25 ms step cannot follow it.
    with pytest.raises(ParameterError) as info:
        SubjectParams(
            code="X", body_mass_kg=10.0, height_m=0.8, orthosis_inertia_kgm2=0.0, coulomb_nm=3.0, viscous_nm_s_rad=10.0
        )
    assert info.value.field == "orthosis_inertia_kgm2"


def test_the_inertia_of_the_issue_is_out_of_range() -> None:
    with pytest.raises(ParameterError) as info:
        SubjectParams(code="X", body_mass_kg=70.0, height_m=1.75, inertia_override_kgm2=1.2e-7)
    assert info.value.field == "inertia_override_kgm2"


def test_the_presets_pass() -> None:
    for subject in (
        SubjectParams(code="A", body_mass_kg=58.0, height_m=1.72),
        SubjectParams(code="B", body_mass_kg=63.0, height_m=1.80, coulomb_nm=0.45, viscous_nm_s_rad=1.6),
    ):
        _drive(subject, seconds=0.5)
