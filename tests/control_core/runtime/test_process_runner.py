"""The control loop in its own process: same behaviour as the in-process runner."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from typing import Any

import numpy as np
import pytest

from control_core.actuators import registry
from control_core.contract import EXERCISE_EXCLUDED, EventKind, Outcome
from control_core.controllers import controller_preset
from control_core.runtime.process_runner import ProcessSessionRunner
from control_core.runtime.runner import RunConfig, StartRefusedError
from control_core.subject import subject_preset
from control_core.trajectories import Hold, Sine
from tests.support.runtime import RELEASES, RunOutput, collect, tolerant


def make(
    trajectory: Sine | Hold,
    initial_angle_rad: float = -0.8,
    backend: str = "sim",
    *,
    backend_options: dict[str, Any] | None = None,
    **runner_options: Any,
) -> ProcessSessionRunner:
    plant = subject_preset("A").plant()
    cfg = RunConfig(controller=controller_preset("apsmc"), trajectory=trajectory, safety=tolerant())
    options = {"plant": plant, "initial_angle_rad": initial_angle_rad, **(backend_options or {})}
    return ProcessSessionRunner(backend, options, cfg, **runner_options)


def test_tracks_and_completes_with_every_sample_delivered() -> None:
    runner = make(Sine(duration_s=2.0))
    runner.start()
    time.sleep(1.2)
    snap = runner.snapshot()
    assert snap["state"] == "running"
    assert snap["tick"] > 500
    out = collect(runner)  # type: ignore[arg-type]
    s = out.samples
    ticks = s["tick"].astype(int)
    assert len(ticks) > 2000
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert out.end.data["status"] == Outcome.COMPLETED
    assert out.end.tick == ticks[-1]
    window = (s["t_s"] >= 1.0) & ((s["flags"].astype(int) & EXERCISE_EXCLUDED) == 0)
    rmse = float(np.sqrt(np.mean((s["q_des_rad"][window] - s["q_rad"][window]) ** 2)))
    assert rmse < 0.05
    assert runner.timing().ticks == len(ticks)
    assert runner.timing().realtime_priority in (True, False)


def test_start_refused_outside_range_of_motion(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner = make(Sine(), initial_angle_rad=0.4)
    with pytest.raises(StartRefusedError, match="outside the range of motion"):
        runner.start()
    assert runner.state == "finished"
    assert not RELEASES  # a child that refuses has stopped its actuator itself


def test_unknown_backend_option_is_refused_at_start() -> None:
    runner = ProcessSessionRunner(
        "sim", {"plant": "not a plant"}, RunConfig(controller=controller_preset("pid"), trajectory=Sine())
    )
    with pytest.raises(StartRefusedError):
        runner.start()


def test_estop_ends_the_session_within_50_ms() -> None:
    runner = make(Hold(angle_rad=-0.6, duration_s=30.0))
    runner.start()
    time.sleep(1.2)
    t_request = time.time()
    runner.estop()
    assert runner.finished.wait(2.0)
    out = collect(runner)  # type: ignore[arg-type]
    assert out.end.data["status"] == Outcome.ESTOPPED
    assert "e-stop" in out.end.reason
    assert len(out.events_of(EventKind.ESTOP)) == 1
    # Stamped by the control process when the motor is off, so the figure does not
    # include this process noticing it (its threads have no real-time priority).
    ended_after_s = out.end.wall_time_s - t_request
    assert ended_after_s < 0.05, f"END {1000 * ended_after_s:.1f} ms after the e-stop request"
    assert out.samples["tau_nm"][-1] == pytest.approx(0.0)


def test_operator_stop_and_new_limits_cross_the_process_boundary() -> None:
    from control_core.controllers import GainLimits

    runner = make(Sine(duration_s=30.0))
    runner.start()
    time.sleep(1.2)
    runner.update_gain_limits(GainLimits(kp_min=50, kp_max=305))
    time.sleep(0.3)
    assert runner.snapshot()["kp"] <= 305 + 1e-9
    runner.stop("done here")
    out = collect(runner)  # type: ignore[arg-type]
    assert out.end.data["status"] == Outcome.STOPPED
    assert len(out.events_of(EventKind.LIMITS_CHANGED)) == 1


def test_sigint_and_sigterm_are_left_to_the_parent() -> None:
    runner = make(Hold(angle_rad=-0.8, duration_s=30.0))
    runner.start()
    time.sleep(0.5)
    pid = runner.child_pid
    assert pid is not None
    for sig in (signal.SIGINT, signal.SIGTERM):
        os.kill(pid, sig)
    time.sleep(0.5)
    assert runner.state == "running" and not runner.finished.is_set()
    runner.stop("the parent stops it in order")
    out = collect(runner)  # type: ignore[arg-type]
    assert out.end.data["status"] == Outcome.STOPPED


def hold_then_signal(sig: signal.Signals) -> tuple[ProcessSessionRunner, RunOutput, float]:
    """Run a hold for 1 s, send ``sig`` to the control process; the runner, its output and
    the seconds from the signal to ``finished``."""
    runner = make(Hold(angle_rad=-0.8, duration_s=30.0))
    runner.start()
    time.sleep(1.0)
    assert not RELEASES  # nothing released while the control process runs
    pid = runner.child_pid
    assert pid is not None
    t_signal = time.monotonic()
    os.kill(pid, sig)
    try:
        assert runner.finished.wait(5.0)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    elapsed_s = time.monotonic() - t_signal
    out = collect(runner)  # type: ignore[arg-type]
    assert out.end.data["status"] == Outcome.FAULTED
    ticks = out.samples["tick"].astype(int)
    assert np.array_equal(ticks, np.arange(len(ticks)))  # what it wrote before is kept
    assert len(ticks) > 800
    return runner, out, elapsed_s


def test_killed_control_process_ends_the_session_as_faulted() -> None:
    RELEASES.clear()
    runner, out, _ = hold_then_signal(signal.SIGKILL)
    assert "control process ended unexpectedly" in out.end.reason
    assert runner.motor_released is None  # a simulated leg dies with the process


def test_killed_control_process_has_its_motor_released(monkeypatch: pytest.MonkeyPatch) -> None:
    """The release goes to the backend's releaser with the session's options.

    The ``can`` releaser itself is tested against the emulated motor in
    ``test_can_backend.py``; a ``can`` control process cannot reach that motor here
    (python-can's virtual bus does not cross processes), so a recording releaser stands
    in for the ``sim`` backend.
    """
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner, out, _ = hold_then_signal(signal.SIGKILL)
    assert out.end.reason.endswith("; motor released"), out.end.reason
    assert runner.motor_released is True
    assert [runner.backend_options] == RELEASES


def test_hung_control_process_is_killed_and_its_motor_released(monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGSTOP freezes the control process for real: no tick, no answer, no exit."""
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner, out, elapsed_s = hold_then_signal(signal.SIGSTOP)
    assert runner.hang_timeout_s == 0.5
    assert "stopped responding" in out.end.reason and out.end.reason.endswith("; motor released"), out.end.reason
    assert [runner.backend_options] == RELEASES
    assert 0.5 <= elapsed_s < 2.0, elapsed_s


def test_a_slow_actuator_stop_after_the_last_tick_is_not_taken_for_a_hang(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner = make(Sine(duration_s=0.5), backend_options={"stop_delay_s": 1.5})
    runner.start()
    out = collect(runner)  # type: ignore[arg-type]
    assert out.end.data["status"] == Outcome.COMPLETED, out.end.reason
    assert not RELEASES and runner.motor_released is None


def test_an_actuator_stop_that_never_ends_is_killed_and_released(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner = make(Sine(duration_s=0.5), backend_options={"stop_delay_s": 60.0}, teardown_timeout_s=1.0)
    runner.start()
    assert runner.finished.wait(10.0)
    out = collect(runner)  # type: ignore[arg-type]
    assert out.end.data["status"] == Outcome.FAULTED
    assert "still stopping the actuator" in out.end.reason, out.end.reason
    assert out.end.reason.endswith("; motor released")
    assert [runner.backend_options] == RELEASES
    assert len(out.samples["tick"]) >= 490  # the whole run is kept


def test_control_process_dying_while_starting_has_its_motor_released(monkeypatch: pytest.MonkeyPatch) -> None:
    """It may already have entered motor mode: the parent releases the motor."""
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner = make(Hold(angle_rad=-0.8, duration_s=30.0))
    errors: list[BaseException] = []

    def start() -> None:
        try:
            runner.start()
        except BaseException as exc:
            errors.append(exc)

    starter = threading.Thread(target=start)
    starter.start()
    deadline = time.monotonic() + 10.0
    while runner.child_pid is None:
        assert time.monotonic() < deadline
        time.sleep(0.001)
    os.kill(runner.child_pid, signal.SIGKILL)  # long before it can report "started"
    starter.join(20.0)
    assert len(errors) == 1 and isinstance(errors[0], StartRefusedError), errors
    assert str(errors[0]).endswith("; motor released"), errors[0]
    assert [runner.backend_options] == RELEASES


def test_normal_end_releases_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(registry.BACKENDS, "sim", "tests.support.recording_sim")
    RELEASES.clear()
    runner = make(Sine(duration_s=0.5))
    runner.start()
    assert runner.finished.wait(10.0)
    assert runner.outcome == Outcome.COMPLETED
    assert not RELEASES and runner.motor_released is None
