"""A session that faults keeps the first reason, whatever the loop raises afterwards.

The leg of the issue (J = 1.2e-7 kg m^2, below the subject bounds, built here directly
as a plant) diverges within a few ticks: the supervisor trips on its speed, and the
next plant steps raise ``math domain error`` (the cosine of an infinite angle). The
session must end faulted with the supervisor's reason; the error is recorded as an
event of its own.
"""

from __future__ import annotations

from control_core.actuators.registry import create_actuator
from control_core.contract import EventKind, Outcome
from control_core.plant import PlantParams
from control_core.trajectories import Hold
from tests.support.runtime import collect, make_runner


def test_an_error_after_a_trip_keeps_the_trip_reason() -> None:
    plant = PlantParams(inertia_kgm2=1.2e-7, gravity_torque_nm=6.0)
    actuator = create_actuator("sim", plant=plant, initial_angle_rad=-0.8)
    runner = make_runner(actuator=actuator, trajectory=Hold(angle_rad=-0.5, duration_s=2.0))
    runner.start()
    out = collect(runner)
    trips = out.events_of(EventKind.SAFETY_TRIP)
    assert trips, out.events
    first = trips[0].reason
    assert not first.startswith("control loop error"), first
    assert out.end.data["status"] == str(Outcome.FAULTED)
    assert out.end.reason.startswith(first), (first, out.end.reason)
    errors = [e.reason for e in trips if e.reason.startswith("control loop error")]
    assert errors, "the plant's error after the trip should be recorded as an event"
