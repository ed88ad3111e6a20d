"""Helpers shared by the runtime tests: build a runner on a backend and collect its output."""

from __future__ import annotations

import queue
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from control_core.actuators.base import Actuator
from control_core.actuators.registry import create_actuator
from control_core.contract import SAMPLE_FIELDS, Event, EventKind, SampleFlag
from control_core.controllers import controller_preset
from control_core.runtime.runner import RunConfig, SessionRunner
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import BaseTrajectory, Sine
from control_core.wind_down import WindDownParams

MACHINE_STALL_S = 0.25
"""Longest stall ridden through (``max_stall_s``) for tests that do not test that check.

The machines these tests run on (shared 2-vCPU VMs, three test processes and browsers
at once) freeze now and then for up to about 100 ms: ``benchmarks/loop_jitter.py``
measures such stalls even in a bare loop that does no work. Tests of tracking, commands,
other faults and the API use this limit so a machine stall does not decide their
outcome; the leg's own budget (:meth:`SafetyLimits.stall_budget_s`) still applies to a
leg that moves while the loop stalls, and the stall policy itself is tested on virtual
time with the default limits (``tests/control_core/runtime/test_stall_policy.py``).
"""

MACHINE_STALL_FEEDBACK_TIMEOUT_S = 0.25
"""Feedback-timeout limit for the same tests, for the same reason.

A stall that freezes the host while the loop waits for the emulated motor's reply (most
of every tick on ``can-emulated``) ends with the reply window closed and the last fresh
reading a stall old, so the supervisor trips with "feedback stale". The feedback check
itself is tested with short limits (``test_stale_feedback_trips_after_the_timeout`` and
the CAN fault tests).
"""


STALL_TOLERANT_SAFETY: dict[str, float] = {
    "max_stall_s": MACHINE_STALL_S,
    "feedback_timeout_s": MACHINE_STALL_FEEDBACK_TIMEOUT_S,
}
"""The same tolerance as the ``safety`` part of a session request (REST, page)."""


def tolerant(**limits: Any) -> SafetyLimits:
    """Safety limits with ``limits`` and the machine-stall tolerance above."""
    return SafetyLimits(**{**STALL_TOLERANT_SAFETY, **limits})


QUICK_WIND_DOWN = WindDownParams(move_speed_rad_s=2.0, min_move_s=0.2, hold_s=0.1, release_s=0.2)
"""A short ending (back to the start angle) for tests that are not about the ending."""


RELEASES: list[dict[str, Any]] = []
"""Options the recording releaser (``tests.support.recording_sim``) was called with, in order."""


def drain(q: queue.Queue[Any]) -> list[Any]:
    """Everything in a queue now."""
    items = []
    while True:
        try:
            items.append(q.get_nowait())
        except queue.Empty:
            return items


@dataclass
class RunOutput:
    """Samples (as named numpy columns) and events of a finished run."""

    samples: dict[str, np.ndarray]
    events: list[Event]
    runner: SessionRunner
    extra: dict[str, Any] = field(default_factory=dict)

    def events_of(self, kind: EventKind) -> list[Event]:
        return [e for e in self.events if e.kind == kind]

    @property
    def end(self) -> Event:
        ends = self.events_of(EventKind.END)
        assert len(ends) == 1, self.events
        return ends[0]


def collect(runner: SessionRunner, timeout_s: float = 30.0) -> RunOutput:
    """Wait for the runner to finish and gather what it produced."""
    assert runner.join(timeout_s), "runner did not finish in time"
    rows = drain(runner.samples)
    arr = np.array(rows, dtype=np.float64) if rows else np.zeros((0, len(SAMPLE_FIELDS)))
    samples = {name: arr[:, i] for i, name in enumerate(SAMPLE_FIELDS)}
    return RunOutput(samples=samples, events=drain(runner.events), runner=runner)


def make_runner(
    *,
    backend: str = "sim",
    controller: str = "apsmc",
    trajectory: BaseTrajectory | None = None,
    safety: SafetyLimits | None = None,
    actuator: Actuator | None = None,
    subject: str = "A",
    initial_angle_rad: float = -0.8,
    sample_queue_size: int = 100000,
    **config: Any,
) -> SessionRunner:
    """A runner on ``backend`` for preset subject ``subject`` (not started)."""
    plant = subject_preset(subject).plant()
    act = actuator or create_actuator(backend, plant=plant, initial_angle_rad=initial_angle_rad)
    config.setdefault("wind_down", QUICK_WIND_DOWN)
    cfg = RunConfig(
        controller=controller_preset(controller),
        trajectory=trajectory or Sine(duration_s=2.0),
        safety=safety or tolerant(),
        **config,
    )
    return SessionRunner(act, cfg, sample_queue=queue.Queue(maxsize=sample_queue_size))


TORQUE_LIMIT_NM = 18.0
"""The actuator limit of the preset subjects."""
SLACK_TICKS = 30
"""Ticks a safe stop may overrun its nominal duration on a shared machine."""


def assert_safe_stop(out: RunOutput, reason_part: str, trip_tick: int | None = None) -> None:
    """The run ended in a full safe stop after a trip whose reason contains ``reason_part``."""
    s = out.samples
    assert np.all(np.abs(s["tau_nm"]) <= TORQUE_LIMIT_NM + 1e-9)
    end = out.end
    assert reason_part in end.reason, end.reason
    ticks = s["tick"].astype(int)
    assert np.array_equal(ticks, np.arange(len(ticks))), "ticks not contiguous"
    stopping = np.flatnonzero(s["flags"].astype(int) & SampleFlag.SAFE_STOP)
    assert len(stopping) > 0
    first = int(stopping[0])
    if trip_tick is not None:
        assert first <= trip_tick + 1, (first, trip_tick)
    limits = out.runner.config.safety
    bound_ticks = round(limits.safe_stop_duration_s(out.runner.supervisor.estop) / out.runner.config.period_s)
    assert len(ticks) - 1 - first <= bound_ticks + SLACK_TICKS
    assert s["tau_nm"][-1] == pytest.approx(0.0, abs=1e-9)
    # During the stop the torque is at most the damping bound once the first ramp is over.
    ramp_ticks = round(limits.ramp_s / out.runner.config.period_s) + 2
    after_ramp = np.abs(s["tau_nm"][first + ramp_ticks :])
    assert np.all(after_ramp <= limits.damping_torque_max_nm + 1e-9)
    assert not out.runner.actuator.active


def assert_wound_down(out: RunOutput, reason_part: str, *, rest_rad: float, speed_bound_rad_s: float = 0.5) -> None:
    """The run ended with the wind-down: to ``rest_rad``, held, released, never a safe stop."""
    s = out.samples
    flags = s["flags"].astype(int)
    assert reason_part in out.end.reason, out.end.reason
    assert not np.any(flags & SampleFlag.SAFE_STOP), "a safe stop ran"
    ending = np.flatnonzero(flags & SampleFlag.WIND_DOWN)
    assert len(ending) > 0 and np.all(np.diff(ending) == 1) and ending[-1] == len(flags) - 1
    assert s["q_des_rad"][-1] == pytest.approx(rest_rad, abs=1e-3)
    assert s["q_rad"][-1] == pytest.approx(rest_rad, abs=0.1)
    assert abs(s["tau_nm"][-1]) < 0.05 * TORQUE_LIMIT_NM
    released = ending[flags[ending] & SampleFlag.TORQUE_RAMP != 0]
    assert len(released) > 0
    assert np.max(np.abs(s["qd_rad_s"][released])) < speed_bound_rad_s
    assert np.max(np.abs(np.diff(s["tau_nm"][ending[0] - 1 :]))) < 1.0, "the torque jumped"
    assert not out.runner.actuator.active
