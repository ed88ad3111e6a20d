"""The safety supervisor on its own: every check, the first reason kept, the safe-stop profile."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from control_core.safety import SPEED_WINDOW_CHECKS, SafetyLimits, SafetySupervisor, exceeding
from control_core.validation import ParameterError, domains

LIMITS = SafetyLimits(rom_min_rad=-1.5, rom_max_rad=0.0, rom_margin_rad=0.05)


def check(sup: SafetySupervisor, **changes: float | bool | int) -> str | None:
    """``sup.check`` of a quiet, in-range tick with some values changed."""
    values: dict[str, float | bool | int] = {
        "now_s": 1.0,
        "angle_rad": -0.8,
        "velocity_rad_s": 0.1,
        "fresh": True,
        "error_code": 0,
        "q_des_rad": -0.8,
        "torque_nm": 2.0,
        "gains_sum": 300.0,
        "stall_s": 0.0,
    }
    values.update(changes)
    return sup.check(**values)  # type: ignore[arg-type]


def test_a_value_just_above_its_limit_never_reads_as_equal() -> None:
    assert exceeding(0.80004, 0.8, 3) == "0.80004"
    assert exceeding(-0.80004, 0.8, 3) == "-0.80004"
    assert exceeding(0.85, 0.8, 3) == "0.850"
    assert exceeding(8.001, 8.0, 2) == "8.001"


def test_a_quiet_tick_passes() -> None:
    assert check(SafetySupervisor(LIMITS)) is None


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"angle_rad": -1.56}, "left the range of motion"),
        ({"angle_rad": 0.051}, "left the range of motion"),
        ({"q_des_rad": 0.0, "angle_rad": -0.85}, "tracking error 0.850 rad above the limit"),
        ({"angle_rad": math.nan}, "non-finite feedback"),
        ({"velocity_rad_s": math.inf}, "non-finite feedback"),
        ({"torque_nm": math.nan}, "non-finite controller values"),
        ({"gains_sum": math.inf}, "non-finite controller values"),
        ({"stall_s": 0.051}, "the computer was too busy"),
    ],
)
def test_each_check_trips_with_its_reason(changes: dict[str, float], reason: str) -> None:
    found = check(SafetySupervisor(LIMITS), **changes)
    assert found is not None and reason in found, found


def test_the_margin_lets_a_small_overrun_through() -> None:
    assert check(SafetySupervisor(LIMITS), angle_rad=-1.54, q_des_rad=-1.5) is None
    assert check(SafetySupervisor(LIMITS), angle_rad=0.04, q_des_rad=0.0) is None


def run_checks(sup: SafetySupervisor, angles: np.ndarray, dt_s: float = 0.001) -> tuple[int, str] | None:
    """Check a leg at ``angles`` (one per tick), its velocity the backward difference; the first trip."""
    for k, q in enumerate(angles):
        v = 0.0 if k == 0 else (q - angles[k - 1]) / dt_s
        found = check(sup, now_s=k * dt_s, angle_rad=float(q), velocity_rad_s=float(v), q_des_rad=float(q))
        if found is not None:
            return k, found
    return None


def test_an_overspeed_trips_with_the_speed_in_its_reason() -> None:
    angles = -0.2 - 8.5 * 0.001 * np.arange(60)  # 8.5 rad/s toward extension's other end
    tripped = run_checks(SafetySupervisor(LIMITS), angles)
    assert tripped is not None and "velocity -8.50 rad/s above the limit" in tripped[1], tripped
    assert tripped[0] <= SPEED_WINDOW_CHECKS  # within the window: 10 ms at 1 kHz


def test_an_overspeed_reached_by_accelerating_is_seen_within_a_few_milliseconds() -> None:
    # From rest at 1000 rad/s^2 (far beyond what a held command gives the knee): 8 rad/s at 8 ms.
    t = 0.001 * np.arange(100)
    tripped = run_checks(SafetySupervisor(LIMITS), -0.2 - 0.5 * 1000.0 * t**2)
    assert tripped is not None and "velocity" in tripped[1]
    assert 8 < tripped[0] <= 8 + SPEED_WINDOW_CHECKS // 2 + 1, tripped  # the window's half: 5 ms late


@pytest.mark.parametrize("swing_rad_s", [0.0, 3.0])
def test_five_mrad_of_encoder_noise_does_not_trip_the_velocity_check(swing_rad_s: float) -> None:
    """A leg still, or swinging at 3 rad/s, read with 5 mrad of noise for 60 s: its one-tick
    velocity is far past the 8 rad/s limit again and again, its speed over 10 ms is not."""
    rng = np.random.default_rng(5)
    t = 0.001 * np.arange(60_000)
    true = -0.8 + 0.5 * np.sin(swing_rad_s / 0.5 * t)
    noisy = true + rng.normal(0.0, 0.005, t.size)
    assert np.count_nonzero(np.abs(np.diff(noisy)) / 0.001 > LIMITS.velocity_limit_rad_s) > 1000
    sup = SafetySupervisor(dataclasses.replace(LIMITS, tracking_error_limit_rad=1.0))
    assert run_checks(sup, noisy) is None


def test_motor_error_is_named_by_the_backend() -> None:
    sup = SafetySupervisor(LIMITS, fault_name={2: "over-current"}.get)  # type: ignore[arg-type]
    assert check(sup, error_code=2) == "motor error 2 (over-current)"
    assert check(SafetySupervisor(LIMITS), error_code=9) == "motor error 9 (code 9)"


def test_stale_feedback_trips_only_after_the_timeout() -> None:
    sup = SafetySupervisor(SafetyLimits(feedback_timeout_s=0.01))
    assert check(sup, now_s=1.0) is None
    assert check(sup, now_s=1.009, fresh=False) is None
    found = check(sup, now_s=1.0111, fresh=False)
    assert found is not None and found.startswith("feedback stale for 11.1 ms")
    # A fresh reading resets the clock.
    sup = SafetySupervisor(SafetyLimits(feedback_timeout_s=0.01))
    check(sup, now_s=1.0)
    check(sup, now_s=1.008, fresh=False)
    assert check(sup, now_s=1.009, fresh=True) is None
    assert check(sup, now_s=1.018, fresh=False) is None


def test_start_check() -> None:
    sup = SafetySupervisor(LIMITS)
    assert sup.start_check(-0.8) is None
    refusal = sup.start_check(-1.6)
    assert refusal is not None and "outside the range of motion" in refusal
    assert "not finite" in str(sup.start_check(math.nan))


def test_the_first_reason_stays_and_an_estop_shortens_the_stop() -> None:
    sup = SafetySupervisor(LIMITS)
    assert sup.trip("tracking error", 1.0, 6.0)
    assert not sup.trip("velocity", 1.01, 5.0)
    assert sup.reason == "tracking error" and not sup.estop
    assert not sup.trip("e-stop", 1.02, 4.0, estop=True)
    assert sup.reason == "tracking error" and sup.estop
    # Restarted from 4 N m on the short profile: done after 2 * 5 ms + 10 ms.
    torque, done = sup.safe_stop_torque(1.02 + LIMITS.safe_stop_duration_s(estop=True) + 1e-6, 0.0)
    assert torque == 0.0 and done


def test_safe_stop_profile_by_hand() -> None:
    limits = SafetyLimits(ramp_s=0.02, damping_s=0.2, damping_nm_s_rad=2.0, damping_torque_max_nm=5.0)
    sup = SafetySupervisor(limits)
    sup.trip("fault", 10.0, 8.0)
    velocity = 1.5  # damping command -3 N m
    assert sup.safe_stop_torque(10.0, velocity) == (8.0, False)
    assert sup.safe_stop_torque(10.01, velocity)[0] == pytest.approx(0.5 * 8.0 + 0.5 * -3.0)
    assert sup.safe_stop_torque(10.1, velocity) == (pytest.approx(-3.0), False)
    assert sup.safe_stop_torque(10.23, velocity)[0] == pytest.approx(0.5 * -3.0)
    assert sup.safe_stop_torque(10.2401, velocity) == (0.0, True)
    # The damping command is bounded, and zero when the velocity is not trustworthy.
    assert sup.safe_stop_torque(10.1, 10.0)[0] == pytest.approx(-5.0)
    assert sup.safe_stop_torque(10.1, math.nan)[0] == 0.0
    assert limits.safe_stop_duration_s() == pytest.approx(0.24)


def test_limits_are_validated_naming_the_field() -> None:
    with pytest.raises(ParameterError) as err:
        SafetyLimits(rom_min_rad=0.1, rom_max_rad=0.0)
    assert err.value.field == "rom_min_rad"
    with pytest.raises(ParameterError) as err:
        SafetyLimits(max_stall_s=0)
    assert err.value.field == "max_stall_s"
    with pytest.raises(ParameterError) as err:
        SafetyLimits(max_stall_s=5.0)
    assert err.value.field == "max_stall_s"
    with pytest.raises(ParameterError) as err:
        SafetyLimits(feedback_timeout_s=-1)
    assert err.value.field == "feedback_timeout_s"


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("estop_ramp_s", 10.0),
        ("ramp_s", 5.0),
        ("velocity_limit_rad_s", 1e12),
        ("rom_min_rad", -1e9),
        ("damping_s", -0.1),
    ],
)
def test_limits_outside_their_declared_domain_are_refused_by_the_core_itself(name: str, value: float) -> None:
    """Before, only the HTTP schema bounded them: ``SafetyLimits(estop_ramp_s=10)`` was accepted."""
    with pytest.raises(ParameterError) as err:
        SafetyLimits(**{name: value})
    assert err.value.field == name


def test_every_limit_declares_its_domain_and_its_default_lies_in_it() -> None:
    declared = domains(SafetyLimits)
    assert set(declared) == {f.name for f in dataclasses.fields(SafetyLimits)}
    defaults = SafetyLimits()
    for name, domain in declared.items():
        domain.check(name, getattr(defaults, name))
