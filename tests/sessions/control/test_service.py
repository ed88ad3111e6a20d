"""The control service below HTTP: a script runs a session with a store and a plan, no web server.

Real parts: a SQLite file, the loop in a control process of its own on the ``sim`` leg,
the recorder thread. What the service refuses is a domain error (a conflict, a field),
and nothing it refuses leaves a row behind but a closed one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from control_core.controllers import controller_preset
from control_core.planner import RunPlan, plan_run
from control_core.subject import SubjectParams
from control_core.trajectories import Hold
from control_core.validation import ParameterError
from sessions.control.service import ControlService
from sessions.errors import ConflictError, NotFoundError, UnavailableError
from sessions.status import SessionStatus
from sessions.store import SessionStore
from sessions.store_roles import StoreRoles


def _hold(seconds: float) -> Callable[[SubjectParams, str, float], RunPlan]:
    def plan_for(subject: SubjectParams, backend: str, capacity_nm: float) -> RunPlan:
        trajectory = Hold(angle_rad=-1.0, duration_s=seconds)
        return plan_run(
            subject, controller_preset("apsmc"), trajectory, backend=backend, actuator_torque_limit_nm=capacity_nm
        )

    return plan_for


@pytest.fixture
def store(tmp_path: Path) -> Iterator[SessionStore]:
    with SessionStore(tmp_path / "script.sqlite3") as opened:
        yield opened


@pytest.fixture
def service(store: SessionStore) -> Iterator[ControlService]:
    control = ControlService(StoreRoles.of_owner(store), "sim")
    yield control
    control.shutdown()


def _wait_idle(service: ControlService, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while service.busy:
        assert time.monotonic() < deadline, "the session did not end"
        time.sleep(0.05)


def test_a_script_runs_a_session_without_a_web_server(store: SessionStore, service: ControlService) -> None:
    subject = store.create_subject("S01", body_mass_kg=70.0, height_m=1.75).id
    info = service.start(subject, None, _hold(1.0))
    assert info.status in (SessionStatus.RUNNING, SessionStatus.COMPLETED)
    assert info.backend == "sim"
    _wait_idle(service)
    done = store.queries.get_session(info.id)
    assert done.status == SessionStatus.COMPLETED, done.reason
    assert done.summary.n_samples > 900
    assert service.state() == "idle"


def test_what_the_service_refuses_is_a_domain_error_and_leaves_no_open_row(
    store: SessionStore, service: ControlService
) -> None:
    subject = store.create_subject("S02", body_mass_kg=70.0, height_m=1.75).id
    with pytest.raises(ParameterError) as refused:
        service.start(subject, "serial", _hold(1.0))
    assert refused.value.field == "backend"

    def too_fast(subject: SubjectParams, backend: str, capacity_nm: float) -> RunPlan:
        raise ParameterError("trajectory.amplitude_rad", "too large")

    with pytest.raises(ParameterError, match="amplitude_rad"):
        service.start(subject, None, too_fast)
    with pytest.raises(NotFoundError):
        service.start(999, None, _hold(1.0))
    assert store.queries.list_sessions() == []  # a refused plan writes no row

    running = service.start(subject, None, _hold(20.0))
    with pytest.raises(ConflictError, match="is running"):
        service.start(subject, None, _hold(1.0))
    with pytest.raises(ParameterError) as limit:
        service.update_limits(running.id, safety={"velocity_limit_rad_s": -1.0})
    assert limit.value.field.startswith("safety.")
    assert service.update_limits(running.id, gain_limits={"kp_max": 400.0})["gain_limits"].kp_max == 400.0
    assert service.stop(running.id) == "stopping"
    _wait_idle(service)
    assert store.queries.get_session(running.id).status == SessionStatus.STOPPED
    with pytest.raises(ConflictError, match="not running"):
        service.stop(running.id)


def test_a_store_that_records_nothing_refuses_every_start(store: SessionStore) -> None:
    subject = store.create_subject("S03", body_mass_kg=70.0, height_m=1.75).id
    service = ControlService(StoreRoles.history_only(store, "the clinic station records no session"), "sim")
    with pytest.raises(UnavailableError, match="clinic station"):
        service.start(subject, None, _hold(1.0))


def _states_until_idle(service: ControlService, timeout_s: float = 30.0) -> list[dict[str, object]]:
    """Each change of (state, exercise_end_t_s, ending) of the live state, until the session has ended."""
    seen: list[dict[str, object]] = []
    deadline = time.monotonic() + timeout_s
    while True:
        live = service.live_state()
        key = {k: live[k] for k in ("state", "exercise_end_t_s", "ending")}
        if not seen or seen[-1] != key:
            seen.append({**key, "t_s": live.get("t_s")})
            seen[-1].pop("t_s")
        if not service.busy and live["state"] == "idle":
            return seen
        assert time.monotonic() < deadline, seen
        time.sleep(0.01)


def test_after_a_stop_the_state_says_the_leg_is_brought_to_rest_and_then_how_it_ended(
    store: SessionStore, service: ControlService
) -> None:
    # The page said "running" with time left for the 6-8 s the leg took to come to rest.
    subject = store.create_subject("S04", body_mass_kg=70.0, height_m=1.75).id
    info = service.start(subject, None, _hold(30.0))
    while (service.live_state().get("t_s") or 0.0) < 1.0:
        time.sleep(0.02)
    service.stop(info.id)
    seen = _states_until_idle(service)
    states = [s["state"] for s in seen]
    assert states[0] in ("running", "stopping")
    assert "stopping" in states and states[-1] == "idle"
    assert states.index("stopping") < len(states) - 1
    stopping = [s for s in seen if s["state"] == "stopping"]
    # "stopping" from the request on; the exercise's end time once the loop has taken it.
    end_t = stopping[-1]["exercise_end_t_s"]
    assert isinstance(end_t, float) and 1.0 <= end_t < 5.0
    assert all(s["ending"] is None for s in stopping)
    assert seen[-1] == {"state": "idle", "exercise_end_t_s": end_t, "ending": "stopped"}


def test_a_completed_session_says_completed_once_at_rest(store: SessionStore, service: ControlService) -> None:
    subject = store.create_subject("S05", body_mass_kg=70.0, height_m=1.75).id
    service.start(subject, None, _hold(1.0))
    seen = _states_until_idle(service)
    assert "stopping" in [s["state"] for s in seen]
    assert seen[-1]["ending"] == "completed"
    assert seen[-1]["exercise_end_t_s"] == pytest.approx(1.0, abs=0.01)
