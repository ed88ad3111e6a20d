"""Trajectory kinds, the fade-in and the range-of-motion check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from control_core.subject import subject_preset
from control_core.trajectories import (
    FadeIn,
    Hold,
    MinimumJerk,
    SafetyStep,
    Sine,
    TrajectoryLimitError,
    check_trajectory,
    make_trajectory,
    min_jerk_shape,
    trajectory_dict,
)
from control_core.validation import ParameterError


def _numeric_velocity(traj: object, t: float, h: float = 1e-6) -> float:
    return (traj.position(t + h) - traj.position(t - h)) / (2 * h)  # type: ignore[attr-defined]


def test_the_defaults_are_round_clinical_degrees() -> None:
    # The page shows its defaults in degrees: they were radian values (45.8, 34.4 deg).
    assert math.degrees(-Sine().centre_rad) == pytest.approx(45.0, abs=1e-12)
    assert math.degrees(Sine().amplitude_rad) == pytest.approx(35.0, abs=1e-12)
    assert math.degrees(-Hold().angle_rad) == pytest.approx(45.0, abs=1e-12)
    assert [round(math.degrees(-a), 9) for a in (MinimumJerk().start_rad, MinimumJerk().end_rad)] == [70.0, 25.0]


def test_sine_values() -> None:
    s = Sine(-0.8, 0.6)  # the paper's: -0.8 + 0.6 sin(2 pi t / 1 s)
    np.testing.assert_allclose([s.position(t) for t in (0, 0.25, 0.5, 0.75)], [-0.8, -0.2, -0.8, -1.4], atol=1e-12)
    np.testing.assert_allclose(s.velocity(0.0), 0.6 * 2 * math.pi, rtol=1e-12)
    for t in (0.1, 0.37, 0.9):
        np.testing.assert_allclose(s.velocity(t), _numeric_velocity(s, t), rtol=1e-6)


def test_safety_step_values() -> None:
    s = SafetyStep()  # the paper's safety test, from its sine
    sine = Sine(-0.8, 0.6)
    for t in (0.0, 1.3, 2.49):
        assert s.position(t) == sine.position(t) and s.velocity(t) == sine.velocity(t)
    assert s.position(2.5) == -0.2 and s.position(4.0) == -0.2 and s.velocity(3.0) == 0.0
    np.testing.assert_allclose(s.position(2.5 - 1e-9) - s.position(2.5), -0.6, atol=1e-6)  # the intended 0.6 rad jump


def test_hold_values() -> None:
    h = Hold(angle_rad=-1.0, duration_s=3.0)
    assert h.position(0.0) == h.position(2.0) == -1.0 and h.velocity(1.0) == 0.0


def test_minimum_jerk_values() -> None:
    m = MinimumJerk(start_rad=-1.2, end_rad=-0.4, move_time_s=2.0, start_time_s=0.5, duration_s=4.0)
    assert m.position(0.0) == -1.2 and m.position(0.5) == -1.2 and m.velocity(0.2) == 0.0
    np.testing.assert_allclose(m.position(1.5), -0.8, rtol=1e-12)  # s(1/2) = 1/2: the midpoint
    np.testing.assert_allclose(m.velocity(1.5), 1.875 * 0.8 / 2.0, rtol=1e-12)  # peak speed
    assert m.position(2.5) == -0.4 and m.position(3.9) == -0.4 and m.velocity(3.0) == 0.0
    # s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 at tau = 0.25
    s, ds = min_jerk_shape(0.25)
    np.testing.assert_allclose(s, 10 * 0.25**3 - 15 * 0.25**4 + 6 * 0.25**5, rtol=1e-12)
    np.testing.assert_allclose(ds, 30 * 0.25**2 - 60 * 0.25**3 + 30 * 0.25**4, rtol=1e-12)
    for t in (0.7, 1.1, 2.3):
        np.testing.assert_allclose(m.velocity(t), _numeric_velocity(m, t), rtol=1e-6)


def test_fade_in_starts_at_start_angle_without_jump_and_joins_inner() -> None:
    inner = Sine(duration_s=5.0)
    f = FadeIn(inner, start_angle_rad=-1.5, fade_s=1.0)
    assert f.position(0.0) == -1.5 and f.velocity(0.0) == 0.0
    assert f.fading(0.5) and not f.fading(1.0)
    ts = np.arange(0.0, 2.0, 0.001)
    q = np.array([f.position(t) for t in ts])
    assert np.max(np.abs(np.diff(q))) < 0.01  # no jump anywhere (max inner slope 3.8 rad/s * 1 ms)
    for t in (1.0, 1.3, 4.9):
        assert f.position(t) == inner.position(t) and f.velocity(t) == inner.velocity(t)
    for t in (0.2, 0.6, 0.99):
        np.testing.assert_allclose(f.velocity(t), _numeric_velocity(f, t), rtol=1e-5, atol=1e-6)
    assert f.kind == "sine" and f.duration_s == 5.0


def test_fade_in_of_zero_length_is_the_inner_trajectory() -> None:
    inner = Hold(angle_rad=-0.9)
    assert FadeIn(inner, start_angle_rad=-1.5, fade_s=0.0).position(0.0) == -0.9


def test_check_accepts_the_paper_trajectories() -> None:
    subj = subject_preset("A")
    for traj in (Sine(), SafetyStep(), Hold(), MinimumJerk(), FadeIn(Sine(), start_angle_rad=-1.57, fade_s=2.0)):
        check_trajectory(traj, subj.rom_min_rad, subj.rom_max_rad, subj.velocity_limit_rad_s)


def test_check_refuses_leaving_the_rom_and_says_where() -> None:
    subj = subject_preset("A")  # ROM [-1.75, 0.05]
    with pytest.raises(TrajectoryLimitError) as err:
        check_trajectory(Sine(amplitude_rad=1.0), subj.rom_min_rad, subj.rom_max_rad, 100.0)
    e = err.value
    assert e.field == "trajectory"
    assert "range of motion [-1.750, 0.050]" in e.reason and "above the maximum" in e.reason
    assert 0.0 < e.t_s < 0.25 and e.value > 0.05
    assert f"t = {e.t_s:.3f} s" in e.reason
    with pytest.raises(TrajectoryLimitError, match="below the minimum"):
        check_trajectory(Sine(centre_rad=-1.2, amplitude_rad=0.6), subj.rom_min_rad, subj.rom_max_rad, 100.0)


def test_check_refuses_excess_speed() -> None:
    with pytest.raises(TrajectoryLimitError, match="above the velocity limit") as err:
        check_trajectory(Sine(period_s=0.5), -1.75, 0.05, 6.0)  # 0.6 * 4 pi = 7.5 rad/s
    assert err.value.t_s == 0.0


def test_make_trajectory_round_trip_and_errors() -> None:
    m = MinimumJerk(start_rad=-1.0, end_rad=-0.5)
    assert make_trajectory(**trajectory_dict(m)) == m
    with pytest.raises(ParameterError, match="unknown trajectory"):
        make_trajectory("spiral")
    with pytest.raises(ParameterError) as err:
        make_trajectory("hold", amplitude_rad=0.3)
    assert err.value.field == "trajectory"
    with pytest.raises(ParameterError) as err:
        Sine(period_s=0.0)
    assert err.value.field == "period_s"


def _dense_check(traj: object, rom: tuple[float, float], v_max: float, step_s: float = 0.002) -> str | None:
    """The check by sampling the whole duration: the reference for the sampling windows."""
    n = max(1, math.ceil(traj.duration_s / step_s))  # type: ignore[attr-defined]
    for i in range(n + 1):
        t = min(i * step_s, traj.duration_s)  # type: ignore[attr-defined]
        q = traj.position(t)  # type: ignore[attr-defined]
        if q < rom[0]:
            return "rom_min"
        if q > rom[1]:
            return "rom_max"
        if abs(traj.velocity(t)) > v_max:  # type: ignore[attr-defined]
            return "velocity"
    return None


@settings(max_examples=150, deadline=None)
@given(
    kind=st.sampled_from(["sine", "safety_step", "min_jerk", "hold"]),
    a=st.floats(-1.6, -0.1),
    b=st.floats(0.0, 0.8),
    period=st.floats(0.3, 5.0),
    duration=st.floats(0.5, 40.0),
    fade=st.floats(0.0, 3.0),
    start=st.floats(-1.7, 0.0),
)
@example(kind="sine", a=-1.50390625, b=0.5, period=1.0, duration=1.0, fade=9.87156629976919e-120, start=0.0)
def test_sampling_windows_find_what_dense_sampling_finds(
    kind: str, a: float, b: float, period: float, duration: float, fade: float, start: float
) -> None:
    inner: Sine | SafetyStep | MinimumJerk | Hold
    if kind == "sine":
        inner = Sine(centre_rad=a, amplitude_rad=b, period_s=period, duration_s=duration)
    elif kind == "safety_step":
        inner = SafetyStep(
            centre_rad=a,
            amplitude_rad=b,
            period_s=period,
            switch_time_s=duration / 2,
            final_rad=a + b / 2,
            duration_s=duration,
        )
    elif kind == "min_jerk":
        inner = MinimumJerk(
            start_rad=a, end_rad=a + b, move_time_s=period, start_time_s=duration / 4, duration_s=duration
        )
    else:
        inner = Hold(angle_rad=a, duration_s=duration)
    rom, v_max = (-1.5, 0.0), 3.0
    for traj in (inner, FadeIn(inner, start, fade)):
        expected = _dense_check(traj, rom, v_max)
        try:
            check_trajectory(traj, rom[0], rom[1], v_max)
        except TrajectoryLimitError as exc:
            assert expected is not None, (traj, exc.limit)
            # The limit named is broken where it says. It may be another limit than the
            # dense grid's first when two are broken within one step of each other (a
            # fade-in of 1e-119 s: the sine's centre is below the range from t = 0+, and
            # the grid first sees its speed at t = 0.002 s).
            assert _broken_at(traj, exc, rom, v_max), (traj, exc.limit, exc.t_s, exc.value)
        else:
            assert expected is None, (traj, expected)


def _broken_at(traj: object, exc: TrajectoryLimitError, rom: tuple[float, float], v_max: float) -> bool:
    """Whether the refusal's limit is broken at its time, with the value it reports."""
    if exc.limit == "velocity":
        v = traj.velocity(exc.t_s)  # type: ignore[attr-defined]
        return bool(v == exc.value and abs(v) > v_max)
    q = traj.position(exc.t_s)  # type: ignore[attr-defined]
    return bool(q == exc.value and (q < rom[0] if exc.limit == "rom_min" else q > rom[1]))


def test_a_minimum_jerk_move_ending_on_the_range_edge_stays_inside_it() -> None:
    """Found by the property test above: the rounded blend exceeded 1 just before the move's end."""
    traj = MinimumJerk(
        start_rad=-0.8,
        end_rad=-1.1102230246251565e-16,
        move_time_s=3.0,
        start_time_s=5.187434690512416,
        duration_s=20.749738762049663,
    )
    assert _dense_check(traj, (-1.5, 0.0), 3.0) is None
    check_trajectory(traj, -1.5, 0.0, 3.0)
    assert all(min_jerk_shape(1.0 - k * 2.0**-53)[0] <= 1.0 for k in range(1, 4096))
