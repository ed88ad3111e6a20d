"""The recorder fed by the real control loop (both runners) on the simulated leg.

The long session (30 s of a sine) runs on virtual time: what it tests is the summary
and the wind-down the recorder keeps, not the machine's pacing.
"""

from __future__ import annotations

import queue
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from control_core.actuators.registry import create_actuator
from control_core.contract import EXERCISE_EXCLUDED, SampleFlag
from control_core.controllers import controller_preset
from control_core.plant import resting_angle_rad
from control_core.runtime.process_runner import ProcessSessionRunner
from control_core.runtime.runner import RunConfig, SessionRunner
from control_core.subject import subject_preset
from control_core.trajectories import Sine
from control_core.wind_down import WindDownParams
from sessions import Recorder, SessionStore
from sessions.status import SessionStatus
from tests.support.runtime import tolerant
from tests.support.virtual_loop import runner_for


@pytest.mark.realtime
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize("where", ["thread", "process"])
def test_real_loop_loses_no_tick_and_summary_matches(tmp_path: Path, where: str) -> None:
    store = SessionStore(tmp_path / "s.sqlite3")
    subject = store.create_subject("R01", body_mass_kg=58.0, height_m=1.72)
    plant = subject_preset("A").plant()
    cfg = RunConfig(controller=controller_preset("apsmc"), trajectory=Sine(duration_s=3.0), safety=tolerant())
    sid = store.create_session(subject.id, {"test": where}, controller="apsmc", trajectory_kind="sine", backend="sim")
    samples: queue.Queue[Any] = queue.Queue(maxsize=60000)
    events: queue.Queue[Any] = queue.Queue()
    runner: SessionRunner | ProcessSessionRunner
    if where == "thread":
        act = create_actuator("sim", plant=plant, initial_angle_rad=-0.8)
        runner = SessionRunner(act, cfg, sample_queue=samples, event_queue=events)
    else:
        runner = ProcessSessionRunner(
            "sim", {"plant": plant, "initial_angle_rad": -0.8}, cfg, sample_queue=samples, event_queue=events
        )
    recorder = Recorder(store, sid, samples, events)
    recorder.start()
    runner.start()
    assert runner.join(20.0)
    assert recorder.join(20.0)
    assert not recorder.failed.is_set(), recorder.error
    info = store.queries.get_session(sid)
    assert info.status == SessionStatus.COMPLETED
    window = store.queries.get_samples_window(sid, 0.0, 1e9)
    ticks = np.asarray(window["tick"])
    assert len(ticks) == runner.timing().ticks
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert store.reader().find_gaps(sid) == []
    exercise = (np.asarray(window["flags"]).astype(int) & EXERCISE_EXCLUDED) == 0
    assert 0 < np.count_nonzero(exercise) < len(ticks)  # the wind-down is recorded, and left out
    err = np.asarray(window["q_des_rad"])[exercise] - np.asarray(window["q_rad"])[exercise]
    rmse = float(np.sqrt(np.mean(err**2)))
    assert info.summary.rmse_rad == pytest.approx(rmse, rel=1e-3)
    kinds = [e.kind for e in store.queries.list_events(sid)]
    assert kinds[0] == "start" and kinds[-1] == "end"
    store.close()


def test_a_completed_30_s_sine_is_summarised_over_the_exercise_only(tmp_path: Path) -> None:
    store = SessionStore(tmp_path / "s.sqlite3")
    subject = store.create_subject("R02", body_mass_kg=58.0, height_m=1.72)
    plant = subject_preset("A").plant()
    rest = resting_angle_rad(plant)
    cfg = RunConfig(
        controller=controller_preset("apsmc"),
        trajectory=Sine(duration_s=30.0),
        wind_down=WindDownParams(rest_angle_rad=rest),
    )
    sid = store.create_session(subject.id, {}, controller="apsmc", trajectory_kind="sine", backend="sim")
    runner = runner_for(cfg, plant, initial_angle_rad=rest)
    recorder = Recorder(store, sid, runner.samples, runner.events)
    recorder.start()
    runner.start()
    assert runner.join(60.0)
    assert recorder.join(20.0)
    info = store.queries.get_session(sid)
    assert info.status == SessionStatus.COMPLETED
    window = store.queries.get_samples_window(sid, 0.0, 1e9)
    flags = np.asarray(window["flags"]).astype(int)
    err = np.abs(np.asarray(window["q_des_rad"]) - np.asarray(window["q_rad"]))
    exercise = (flags & EXERCISE_EXCLUDED) == 0
    wind_down = (flags & SampleFlag.WIND_DOWN) != 0
    assert np.count_nonzero(wind_down) > 1000, "the wind-down is kept, flagged"
    assert np.all(wind_down[np.argmax(wind_down) :]), "the wind-down is the session's end"
    assert info.summary.max_abs_error_rad == pytest.approx(float(err[exercise].max()), rel=1e-6)
    assert info.summary.max_abs_error_rad < 0.1
    # Down at rest, then released slowly: the leg barely moves while the torque goes.
    release = wind_down & ((flags & SampleFlag.TORQUE_RAMP) != 0)
    assert np.count_nonzero(release) > 100
    assert float(np.abs(np.asarray(window["qd_rad_s"])[release]).max()) < 0.1
    assert float(np.asarray(window["q_rad"])[-1]) == pytest.approx(rest, abs=0.05)
    store.close()
