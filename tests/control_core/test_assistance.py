"""The torque an exercise needs from the actuator, from eq. 1 along its desired angle."""

from __future__ import annotations

import math

import pytest

from control_core.assistance import assistance_need, subject_assistance_need, torque_needed_nm
from control_core.plant import static_torque_nm
from control_core.subject import SubjectParams
from control_core.trajectories import Hold, Sine

SUBJECT = SubjectParams(code="S", body_mass_kg=64.0, height_m=1.76)
PLANT = SUBJECT.plant()


def test_holding_still_needs_the_static_torque() -> None:
    _, tau = torque_needed_nm(PLANT, Hold(angle_rad=-1.0, duration_s=2.0))
    assert tau == pytest.approx(static_torque_nm(PLANT, -1.0), abs=1e-9)


def test_a_faster_swing_needs_more_and_the_largest_is_found() -> None:
    slow = assistance_need(PLANT, Sine(period_s=4.0, duration_s=8.0), 18.0)
    fast = assistance_need(PLANT, Sine(period_s=1.0, duration_s=8.0), 18.0)
    assert fast.needed_nm > slow.needed_nm > static_torque_nm(PLANT, Sine().centre_rad)
    t, tau = torque_needed_nm(PLANT, Sine(period_s=1.0, duration_s=8.0))
    assert fast.needed_nm == pytest.approx(max(abs(tau)))
    assert math.isclose(abs(tau[list(t).index(fast.at_s)]), fast.needed_nm)


def test_the_assistance_is_the_smaller_of_f_and_the_subjects_limit() -> None:
    swing = Sine()
    assert subject_assistance_need(SUBJECT, swing, 9.0).available_nm == 9.0
    assert subject_assistance_need(SUBJECT, swing, 500.0).available_nm == SUBJECT.torque_limit_nm
    assert subject_assistance_need(SUBJECT, swing, None).available_nm == SUBJECT.torque_limit_nm
    weak = subject_assistance_need(SUBJECT, swing, 9.0)
    assert not weak.enough and weak.to_dict()["enough"] is False
