"""The planner: from plain values to a checked run, every refusal naming the value to change."""

from __future__ import annotations

import pytest

from control_core.controllers import ControllerKind
from control_core.planner import (
    blame_trajectory,
    build_controller,
    build_trajectory,
    check_trajectory_fits,
    merge_gain_limits,
    merge_safety,
    plan_run,
)
from control_core.plant import resting_angle_rad
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import Hold, MinimumJerk, SafetyStep, Sine, TrajectoryLimitError
from control_core.validation import ParameterError

SUBJECT = subject_preset("A")
ROM = (SUBJECT.rom_min_rad, SUBJECT.rom_max_rad)


def field_of(excinfo: pytest.ExceptionInfo[ParameterError]) -> str:
    return excinfo.value.field


def test_controller_from_its_preset_with_changes() -> None:
    ctrl = build_controller(
        "apid",
        "paper",
        changes={"kp": 350.0},
        adaptation={"kd": 5.0},
        gain_limits={"kp_max": 900.0},
        torque_limit_nm=12.0,
    )
    assert ctrl.kind == ControllerKind.APID
    assert (ctrl.kp, ctrl.ki, ctrl.kd) == (350.0, 2.0, 7.0)
    assert ctrl.adaptation.kd == 5.0 and ctrl.adaptation.kp == 30.0
    assert ctrl.gain_limits.kp_max == 900.0 and ctrl.torque_limit_nm == 12.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "lqr"}, "controller.kind"),
        ({"kind": "pid", "preset": "fast"}, "controller.preset"),
        ({"kind": "pid", "changes": {"kp": -1.0}}, "controller.kp"),
        ({"kind": "pid", "changes": {"gain": 1.0}}, "controller.gain"),
        ({"kind": "apsmc", "adaptation": {"kp": -1.0}}, "controller.adaptation.kp"),
        ({"kind": "apsmc", "gain_limits": {"kd_min": 40.0}}, "controller.gain_limits.kd_min"),
        ({"kind": "apsmc", "gain_limits": {"kp_mx": 4.0}}, "controller.gain_limits.kp_mx"),
        ({"kind": "apsmc", "changes": {"kp": 10.0}}, "controller.kp"),
    ],
)
def test_controller_refusals_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ParameterError) as err:
        build_controller(**kwargs)  # type: ignore[arg-type]
    assert field_of(err) == field


def test_gain_limit_merge_keeps_what_is_not_given() -> None:
    base = build_controller("apsmc").gain_limits
    merged = merge_gain_limits(base, {"kp_max": 800.0})
    assert merged.kp_max == 800.0 and merged.kd_max == base.kd_max
    assert merge_gain_limits(base, None) is base


def test_safety_range_of_motion_can_only_narrow_the_subjects() -> None:
    base = SafetyLimits(rom_min_rad=ROM[0], rom_max_rad=ROM[1])
    wider = merge_safety(base, {"rom_min_rad": -3.0, "rom_max_rad": 1.0}, SUBJECT)
    assert (wider.rom_min_rad, wider.rom_max_rad) == ROM
    narrower = merge_safety(base, {"rom_max_rad": -0.5, "velocity_limit_rad_s": 4.0}, SUBJECT)
    assert narrower.rom_max_rad == -0.5 and narrower.velocity_limit_rad_s == 4.0
    with pytest.raises(ParameterError) as err:
        merge_safety(base, {"rom_max_rad": -2.0}, SUBJECT)
    assert field_of(err) == "safety.rom_max_rad"
    with pytest.raises(ParameterError) as err:
        merge_safety(base, {"tracking_eror": 1.0}, SUBJECT)
    assert field_of(err) == "safety.tracking_eror"


def test_trajectory_parameters_of_another_kind_are_refused() -> None:
    assert build_trajectory("hold", {"angle_rad": -1.0, "kind": "hold"}) == Hold(angle_rad=-1.0)
    with pytest.raises(ParameterError) as err:
        build_trajectory("hold", {"amplitude_rad": 0.1})
    assert field_of(err) == "trajectory.amplitude_rad"
    with pytest.raises(ParameterError) as err:
        build_trajectory("sine", {"period_s": -1.0})
    assert field_of(err) == "trajectory.period_s"
    with pytest.raises(ParameterError) as err:
        build_trajectory("spiral")
    assert field_of(err) == "trajectory.kind"


@pytest.mark.parametrize(
    ("traj", "blamed"),
    [
        (Sine(centre_rad=-0.8, amplitude_rad=1.2, period_s=4.0), "amplitude_rad"),
        (Sine(centre_rad=0.3, amplitude_rad=0.1), "centre_rad"),
        (Sine(amplitude_rad=0.6, period_s=0.3), "period_s"),
        (SafetyStep(final_rad=0.4), "final_rad"),
        (Hold(angle_rad=0.5), "angle_rad"),
        (MinimumJerk(start_rad=-1.2, end_rad=0.4), "end_rad"),
        (MinimumJerk(start_rad=-2.0, end_rad=-0.5), "start_rad"),
        (MinimumJerk(start_rad=-1.4, end_rad=-0.2, move_time_s=0.1), "move_time_s"),
    ],
)
def test_a_trajectory_outside_the_limits_blames_the_parameter_to_change(traj: object, blamed: str) -> None:
    with pytest.raises(TrajectoryLimitError) as err:
        check_trajectory_fits(traj, ROM, SUBJECT.velocity_limit_rad_s)  # type: ignore[arg-type]
    assert err.value.field == f"trajectory.{blamed}"
    assert blame_trajectory(traj, err.value, ROM) == blamed  # type: ignore[arg-type]


def test_plan_of_a_simulated_session() -> None:
    plan = plan_run(SUBJECT, build_controller("apsmc"), Sine(duration_s=5.0), safety={"rom_max_rad": -0.1})
    cfg = plan.run_config
    assert cfg.controller.torque_limit_nm == SUBJECT.torque_limit_nm
    assert cfg.safety.rom_max_rad == -0.1 and cfg.safety.rom_min_rad == SUBJECT.rom_min_rad
    assert plan.initial_angle_rad == pytest.approx(resting_angle_rad(SUBJECT.plant()))
    assert cfg.wearer is not None and cfg.period_s == 0.001
    assert plan.config_json["backend"] == "sim" and plan.config_json["trajectory"]["kind"] == "sine"


def test_plan_of_a_hardware_session_has_no_start_angle_or_simulated_wearer() -> None:
    plan = plan_run(SUBJECT, build_controller("pid"), Sine(duration_s=5.0), backend="can", wearer="paper_disturbance")
    assert plan.initial_angle_rad is None and plan.run_config.wearer is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"backend": "serial"}, "backend"),
        ({"wearer": "angry"}, "wearer"),
        ({"fade_in_s": 0.05}, "fade_in_s"),
        ({"safety": {"velocity_limit_rad_s": 1.0}}, "trajectory.period_s"),
    ],
)
def test_plan_refusals_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ParameterError) as err:
        plan_run(SUBJECT, build_controller("apsmc"), Sine(duration_s=5.0), **kwargs)  # type: ignore[arg-type]
    assert field_of(err) == field
