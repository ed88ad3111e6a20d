"""The pendulum test in the real control loop on the simulated leg.

Phases and trials in the record, the release at exactly zero torque, the same indices
the offline simulator gives, the spastic wearer's lower R2, and the endings: a stop
during the release takes the safe stop, a stop during the lift the wind-down, an
e-stop the short safe stop. The loop runs on virtual time (``tests.support.virtual_loop``):
a stop or e-stop lands at the same tick of the same phase in every run.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from control_core.contract import EventKind, Outcome, SampleFlag
from control_core.pendulum.indices import pendulum_indices
from control_core.pendulum.marking import phases_from_flags
from control_core.pendulum.plan import plan_pendulum
from control_core.pendulum.protocol import PendulumPhase, PendulumProtocol
from control_core.pendulum.recorded import pendulum_trials
from control_core.planner import RunPlan
from control_core.runtime.runner import SessionRunner
from control_core.runtime.timebase import VirtualTime
from control_core.subject import subject_preset
from control_core.validation import ParameterError
from tests.support.runtime import RunOutput, assert_safe_stop, collect
from tests.support.virtual_loop import runner_for, when

SUBJECT = subject_preset("A")
QUICK = PendulumProtocol(
    trials=2,
    hold_s=0.3,
    min_release_s=1.5,
    max_release_s=6.0,
    rest_s=0.2,
    max_lift_speed_rad_s=3.0,
    min_move_time_s=0.6,
)


def _plan(protocol: PendulumProtocol = QUICK, wearer: str = "relaxed") -> RunPlan:
    return plan_pendulum(SUBJECT, protocol, backend="sim", wearer=wearer)


def _runner(plan: RunPlan, clock: VirtualTime | None = None) -> SessionRunner:
    assert plan.initial_angle_rad is not None
    return runner_for(
        plan.run_config,
        SUBJECT.plant(),
        initial_angle_rad=plan.initial_angle_rad,
        torque_limit_nm=plan.run_config.torque_limit_nm,
        time=clock,
    )


def _columns(out: RunOutput) -> dict[str, np.ndarray]:
    cols = dict(out.samples)
    cols["flags"] = cols["flags"].astype(np.int64)
    return cols


def _in_phase(runner: SessionRunner, phase: PendulumPhase) -> Callable[[], bool]:
    return lambda: getattr(runner.exercise, "phase", None) is phase


def _since(clock: VirtualTime, seconds: float, action: Callable[[], None]) -> Callable[[], None]:
    """``action``, ``seconds`` of virtual time from now."""
    return lambda: clock.at(clock.elapsed_s + seconds, action)


def test_two_trials_run_end_to_end_with_phases_trials_and_a_free_release() -> None:
    runner = _runner(_plan())
    runner.start()
    out = collect(runner, 60)
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    s = out.samples
    flags = s["flags"].astype(np.int64)
    phases = phases_from_flags(flags)
    # Every tick is marked, in protocol order, and the ending holds DONE.
    assert phases[0] == PendulumPhase.LIFT
    changes = [int(p) for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert changes == [1, 2, 3, 4, 1, 2, 3, 4, 5]
    # The release writes exactly zero torque; the supervisor never tripped.
    release = phases == PendulumPhase.RELEASE
    assert np.all(s["tau_nm"][release] == 0.0)
    assert not np.any(flags & SampleFlag.SAFE_STOP)
    assert np.max(np.abs(s["tau_nm"])) <= SUBJECT.torque_limit_nm
    # The swing passes below the subject's exercise range: the test's range allows it.
    assert s["q_rad"].min() < SUBJECT.rom_min_rad
    # Phase events name the trial; the record splits into two trials.
    phase_events = [e for e in out.events if e.kind == EventKind.PROTOCOL_PHASE]
    assert [e.data["trial"] for e in phase_events if e.data["phase"] == "release"] == [1, 2]
    trials = pendulum_trials(_columns(out))
    assert [t.trial for t in trials] == [0, 1]
    r2 = [pendulum_indices(t.release.t_s, t.release.angle_rad, t.release.velocity_rad_s).r2 for t in trials]
    assert r2 == pytest.approx([1.4, 1.4], abs=0.05)
    # The lift stays within the bounded speed (min-jerk peak 3 rad/s, tracked by PD).
    lift = phases == PendulumPhase.LIFT
    assert np.max(np.abs(s["qd_rad_s"][lift])) < 3.5
    # The wind-down brings the leg to rest and releases it without a jump.
    ending = np.flatnonzero(flags & SampleFlag.WIND_DOWN)
    assert len(ending) > 0 and ending[-1] == len(flags) - 1
    assert np.all(phases[ending] == PendulumPhase.DONE)
    assert np.max(np.abs(np.diff(s["tau_nm"][ending[0] :]))) < 1.0


def test_a_spastic_wearer_brakes_the_swing_and_lowers_r2() -> None:
    runner = _runner(_plan(PendulumProtocol(**{**QUICK.to_dict(), "trials": 1}), wearer="spastic"))
    runner.start()
    out = collect(runner, 60)
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    (trial,) = pendulum_trials(_columns(out))
    rel = trial.release
    r2 = pendulum_indices(rel.t_s, rel.angle_rad, rel.velocity_rad_s).r2
    assert r2 < 1.15
    # The reflex torque is recorded as the wearer's torque, and only resists flexion.
    tau_h = out.samples["tau_h_nm"]
    assert np.nanmax(tau_h) > 1.0 and np.nanmin(tau_h) >= 0.0


def test_a_stop_during_the_release_takes_the_safe_stop() -> None:
    clock = VirtualTime()
    runner = _runner(_plan(), clock)
    when(
        clock, _in_phase(runner, PendulumPhase.RELEASE), _since(clock, 0.15, lambda: runner.stop("stopped by operator"))
    )
    runner.start()
    out = collect(runner, 30)
    assert out.end.data["status"] == Outcome.STOPPED
    assert "during a free swing" in out.end.reason
    assert_safe_stop(out, "stopped by operator")
    flags = out.samples["flags"].astype(np.int64)
    assert not np.any(flags & SampleFlag.WIND_DOWN)
    # The phase bits still say where it stopped.
    assert phases_from_flags(flags)[-1] == PendulumPhase.RELEASE


def test_an_estop_during_the_release_is_the_short_safe_stop() -> None:
    clock = VirtualTime()
    runner = _runner(_plan(), clock)
    when(clock, _in_phase(runner, PendulumPhase.RELEASE), lambda: runner.estop("e-stop (test)"))
    runner.start()
    out = collect(runner, 30)
    assert out.end.data["status"] == Outcome.ESTOPPED
    assert_safe_stop(out, "e-stop (test)")


def test_a_stop_during_the_lift_winds_down_without_a_jolt() -> None:
    clock = VirtualTime()
    runner = _runner(_plan(), clock)
    when(clock, _in_phase(runner, PendulumPhase.LIFT), _since(clock, 0.3, lambda: runner.stop("stopped by operator")))
    runner.start()
    out = collect(runner, 30)
    assert out.end.data["status"] == Outcome.STOPPED, out.end.reason
    s = out.samples
    flags = s["flags"].astype(np.int64)
    assert not np.any(flags & SampleFlag.SAFE_STOP)
    ending = np.flatnonzero(flags & SampleFlag.WIND_DOWN)
    assert len(ending) > 0
    assert np.max(np.abs(np.diff(s["tau_nm"][ending[0] - 1 :]))) < 1.0
    assert abs(s["tau_nm"][-1]) < 0.5


def test_start_angles_that_cannot_be_tested_are_refused_naming_the_field() -> None:
    with pytest.raises(ParameterError) as low:
        _plan(PendulumProtocol(start_angle_rad=-1.4))
    assert low.value.field == "start_angle_rad" and "resting angle" in low.value.reason
    weak = SUBJECT.with_overrides(torque_limit_nm=5.0)
    with pytest.raises(ParameterError) as heavy:
        plan_pendulum(weak, QUICK, backend="sim")
    assert heavy.value.field == "start_angle_rad" and "the straightest start that can be held is" in heavy.value.reason
    with pytest.raises(ParameterError) as outside:
        _plan(PendulumProtocol(start_angle_rad=0.08))
    assert outside.value.field == "start_angle_rad"
    # A therapist reads these: degrees of flexion, with the value a script sent beside them.
    assert "80° flexion (-1.400 rad)" in low.value.reason and "° above the leg's resting angle" in low.value.reason
    assert "° flexion (" in heavy.value.reason and " rad" not in heavy.value.reason.replace(" rad)", ")")
    assert "5° hyperextension (0.080 rad)" in outside.value.reason
    with pytest.raises(ParameterError) as wearer:
        _plan(wearer="grumpy")
    assert wearer.value.field == "wearer"
