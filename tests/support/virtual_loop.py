"""The real loop on virtual time, with faults injected at exact ticks.

:func:`virtual_runner` builds a :class:`~control_core.runtime.runner.SessionRunner` and a
simulated leg that both follow one :class:`~control_core.runtime.timebase.VirtualTime`:
the leg keeps moving under its last command while the loop is held up, as a real motor
does. :class:`FaultyLeg` is that leg with a script of faults, each at the tick (the
loop's read count) it is given:

- ``stalls``: before that tick's reading the loop is held up for so many seconds (a
  preempted thread, a page fault, a stalled machine), so the next tick starts late
  (``LATE_TICK``) and the deadlines in between are skipped;
- ``silent``: from that tick on, so many readings are stale (a motor that does not
  answer: the last values, ``fresh=False``).

The result does not depend on what the machine does meanwhile: the same script gives
the same samples in every run.
"""

from __future__ import annotations

import queue
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from control_core.actuators.base import ActuatorReading
from control_core.actuators.sim import SimulatedLeg
from control_core.controllers import controller_preset
from control_core.plant import PlantParams
from control_core.runtime.config import RunConfig
from control_core.runtime.runner import SessionRunner
from control_core.runtime.timebase import VirtualTime
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import BaseTrajectory, Sine
from tests.support.runtime import QUICK_WIND_DOWN, RunOutput, collect


@dataclass
class FaultScript:
    """Faults by tick: ``stalls`` {tick: seconds held up}, ``silent`` {tick: stale readings}."""

    stalls: dict[int, float] = field(default_factory=dict)
    silent: dict[int, int] = field(default_factory=dict)


class FaultyLeg(SimulatedLeg):
    """A simulated leg on virtual time that plays a :class:`FaultScript` (see the module docstring)."""

    def __init__(self, plant: PlantParams, time: VirtualTime, script: FaultScript, **options: Any) -> None:
        super().__init__(plant, clock=time.now, **options)
        self.time = time
        self.script = script
        self.reads = 0
        self._silent_left = 0
        self._last: ActuatorReading | None = None

    def _start(self) -> ActuatorReading:
        self._last = super()._start()
        return self._last

    def _read(self) -> ActuatorReading:
        # The loop's tick 0 uses the enable's reading: the first read is tick 1.
        self.reads += 1
        tick = self.reads
        stall_s = self.script.stalls.get(tick)
        if stall_s:
            self.time.stall(stall_s)
        self._silent_left = max(self._silent_left, self.script.silent.get(tick, 0))
        if self._silent_left > 0 and self._last is not None:
            self._silent_left -= 1
            super()._read()  # the leg moves on; the loop just does not hear of it
            last = self._last
            return ActuatorReading(
                last.angle_rad,
                last.velocity_rad_s,
                last.torque_nm,
                last.timestamp_s,
                fresh=False,
                sample_time_s=last.sample_time_s,
            )
        self._last = super()._read()
        return self._last


def virtual_runner(
    *,
    controller: str = "apsmc",
    trajectory: BaseTrajectory | None = None,
    safety: SafetyLimits | None = None,
    subject: str = "A",
    initial_angle_rad: float = -0.8,
    script: FaultScript | None = None,
    time: VirtualTime | None = None,
    plant: PlantParams | None = None,
    sample_queue_size: int = 1_000_000,
    **config: Any,
) -> SessionRunner:
    """A runner and its leg on one virtual clock (not started); ``runner.actuator`` is the leg.

    Unlike :func:`tests.support.runtime.make_runner`, the safety limits default to the
    supervisor's own (no tolerance for a busy machine: nothing here can be held up but
    by the script).
    """
    config.setdefault("wind_down", QUICK_WIND_DOWN)
    config.setdefault("controller", controller_preset(controller))
    config.setdefault("trajectory", trajectory or Sine(duration_s=2.0))
    cfg = RunConfig(safety=safety or SafetyLimits(), realtime_priority=False, **config)
    leg_plant = plant or subject_preset(subject).plant()
    return runner_for(
        cfg,
        leg_plant,
        initial_angle_rad=initial_angle_rad,
        script=script,
        time=time,
        sample_queue_size=sample_queue_size,
    )


def runner_for(
    config: RunConfig,
    plant: PlantParams,
    *,
    initial_angle_rad: float,
    torque_limit_nm: float | None = None,
    script: FaultScript | None = None,
    time: VirtualTime | None = None,
    sample_queue_size: int = 1_000_000,
) -> SessionRunner:
    """A runner of ``config`` and its :class:`FaultyLeg` on one virtual clock (not started)."""
    clock = time or VirtualTime()
    leg = FaultyLeg(
        plant, clock, script or FaultScript(), initial_angle_rad=initial_angle_rad, torque_limit_nm=torque_limit_nm
    )
    if config.realtime_priority:
        config = replace(config, realtime_priority=False)
    samples: queue.Queue[Any] = queue.Queue(maxsize=sample_queue_size)
    return SessionRunner(leg, config, sample_queue=samples, timebase=clock.timebase())


def run_virtual(**kwargs: Any) -> RunOutput:
    """Build, start and run a :func:`virtual_runner` to its end."""
    runner = virtual_runner(**kwargs)
    runner.start()
    return collect(runner, timeout_s=120.0)


def when(time: VirtualTime, condition: Callable[[], bool], action: Callable[[], None], *, after_s: float = 0.0) -> None:
    """Run ``action`` at the first millisecond of virtual time (from ``after_s`` on) at which ``condition`` holds.

    Checked on the loop thread as the clock passes each millisecond: the action happens
    at the same tick in every run.
    """

    def check() -> None:
        if condition():
            action()
        else:
            time.at(time.elapsed_s + 0.001, check)

    time.at(after_s, check)
