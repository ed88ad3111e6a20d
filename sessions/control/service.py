"""The control service: at most one session at a time, its runner and its recorder.

:class:`ControlService` is the only owner of a session's runner. Given a subject, a
backend and a way to plan the run for them (``plan_for``: a request checked by the
server, or :func:`control_core.planner.plan_run` called by a script), it plans the run
against the actuator's capacity, writes the session row once, as ``starting``, opens its
:class:`~sessions.recorder.Recorder` and starts the loop. Starting is serialised by a
lock, so two concurrent starts cannot both succeed: the second sees the first's session
and gets a :class:`~sessions.errors.ConflictError`.

Nothing is undone by deleting: when the plan or the backend is refused no row is
written; once the row exists it becomes ``running``, or is closed ``refused`` with the
reason when the actuator cannot be built or the runner refuses to start (angle outside
the range of motion, actuator did not start), and the caller gets a ConflictError with
that reason.

State seen by clients (``idle`` / ``running`` / ``stopping`` / ``faulted`` /
``estopped``): a session is ``stopping`` from the end of its exercise (or a trip) until
both the loop ended and the recorder closed the row, so ``idle``, ``faulted`` or
``estopped`` means the history is complete; the last two stay until the next start.

E-stop never waits behind anything: it reads the active runner reference without the
lock and sets the runner's flag; an e-stop that arrives while a start is in progress is
applied to that session as soon as its runner exists.

Concurrency: every public method may be called from any thread.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from control_core.actuators.profile import DeviceProfile
from control_core.actuators.registry import (
    HARDWARE_BACKENDS,
)
from control_core.contract import Outcome, SampleFlag, finite_or_none, gain_limit_names
from control_core.planner import RunPlan
from control_core.runtime.commands import EstopLine, LineEstop
from control_core.runtime.interface import LoopState, StartRefusedError
from control_core.subject import SubjectParams
from sessions.control.launch import (
    backend_capacity_nm,
    backend_options,
    prepare_runner,
    session_config,
    stored_subject,
)
from sessions.control.live import ActiveSession, apply_limits
from sessions.errors import ConflictError, UnavailableError
from sessions.models import SessionInfo
from sessions.status import SessionStatus
from sessions.store_roles import StoreRoles

log = logging.getLogger("orthosis.sessions")

SHUTDOWN_REASON = "server shutdown"
"""The reason of a session stopped because the server is shutting down."""


class ControlService:
    """Owns at most one running session.

    Args:
        roles: The server's store, by role (shared with the routes): sessions are
            started where it fills the ``sessions`` role, refused with its reason elsewhere.
        default_backend: Backend of sessions that do not name one.
        loop_in_process: Run the control loop in a child process of its own
            (:class:`ProcessSessionRunner`, the default) rather than in a thread here.
        can_options: Options of the ``can`` backend (interface, channel, bitrate,
            motor_id, model).
        start_lock_timeout_s: Longest wait for a start already in progress.
        can_trace_dir: Write each CAN session's trace there (``session-<id>.asc``).
        estop_line: An e-stop button shared with other processes (the e-stop
            listener's): a press after a start request arrived stops that session.
    """

    def __init__(
        self,
        roles: StoreRoles,
        default_backend: str,
        *,
        loop_in_process: bool = True,
        can_options: dict[str, Any] | None = None,
        start_lock_timeout_s: float = 10.0,
        can_trace_dir: Path | None = None,
        estop_line: EstopLine | None = None,
    ) -> None:
        self.roles = roles
        self.store = roles.history
        self.read_only = roles.sessions is None
        """No session can start here (a read-only history, the clinic station)."""
        self.can_trace_dir = can_trace_dir
        self._device_lock = threading.Lock()
        self._device_holder = ""
        self.loop_in_process = loop_in_process
        self.can_options = dict(can_options or {})
        self.default_backend = default_backend
        self._start_lock = threading.Lock()
        self._limits_lock = threading.Lock()
        self._lock_timeout_s = start_lock_timeout_s
        self._active: ActiveSession | None = None
        self._estops = 0
        self._timing: dict[str, Any] = {}
        self._closed = False
        self.estop_line = estop_line

    # ----- start / stop ----------------------------------------------------------------

    def start(
        self, subject_id: int, backend: str | None, plan_for: Callable[[SubjectParams, str, float], RunPlan]
    ) -> SessionInfo:
        """Start a session of subject ``subject_id`` on ``backend`` (None: the default); returns its row.

        ``plan_for(subject, backend, actuator capacity in N m)`` plans the run; what it
        raises (a refused request) reaches the caller before any row is written.

        Raises:
            ConflictError: A session runs already, the device is held, or the start was refused.
            UnavailableError: No session can start here.
            NotFoundError: No such subject.
            ParameterError: At ``backend``: the backend cannot be built.
        """
        if self.read_only:
            raise UnavailableError(self.roles.why("sessions"))
        if not self._start_lock.acquire(timeout=self._lock_timeout_s):
            raise ConflictError("another start is in progress")
        try:
            if self._closed:
                raise ConflictError("the server is shutting down")
            estops_before = self._estops
            presses_before = self.estop_line.presses if self.estop_line is not None else 0
            record = self.store.queries.get_subject(subject_id)
            subject = stored_subject(record)
            backend = backend or self.default_backend
            options = backend_options(backend, subject, self.device_profile(), self.can_options)
            plan = plan_for(subject, backend, backend_capacity_nm(backend, options))
            if self.busy:
                raise ConflictError(f"session {self._active.id if self._active else '?'} is running; stop it first")
            with self.exclusive("a session"):
                active = self._launch(record.id, subject, plan, options, presses_before)
            if self._estops != estops_before:
                active.runner.estop("e-stop (requested while the session was starting)")
            return self.store.queries.get_session(active.id)
        finally:
            self._start_lock.release()

    @contextmanager
    def exclusive(self, what: str) -> Iterator[None]:
        """Hold the device for ``what`` (a session start, a calibration, a hardware check).

        Raises:
            ConflictError: The device is held by something else.
        """
        if not self._device_lock.acquire(blocking=False):
            raise ConflictError(f"the device is busy ({self._device_holder}); try again when it is done")
        self._device_holder = what
        try:
            yield
        finally:
            self._device_holder = ""
            self._device_lock.release()

    def device_profile(self) -> DeviceProfile:
        """This device's profile as stored."""
        return self.store.device_profile()

    def torque_capacity_nm(self, subject: SubjectParams, backend: str | None = None) -> float:
        """The torque ``backend`` (the default one) gives at the joint for ``subject``, as a session gets it.

        Raises:
            ParameterError: At ``backend``: no such backend, or options it cannot be built with.
        """
        backend = backend or self.default_backend
        return backend_capacity_nm(backend, backend_options(backend, subject, self.device_profile(), self.can_options))

    def _launch(
        self, subject_id: int, subject: SubjectParams, plan: RunPlan, options: dict[str, Any], presses_before: int
    ) -> ActiveSession:
        store = self.roles.need(self.roles.sessions, "sessions")
        cfg = plan.run_config
        model = self.store.queries.current_model(subject_id)
        device = self.device_profile() if plan.backend in HARDWARE_BACKENDS else None
        config = session_config(plan, model, subject, device, self.can_options)
        session_id = store.create_session(
            subject_id,
            config,
            controller=cfg.controller.kind if cfg.controller is not None else None,
            trajectory_kind=cfg.kind,
            backend=plan.backend,
            period_s=cfg.period_s,
            starting=True,
        )
        backend_options = {
            **options,
            "period_s": cfg.period_s,
            "initial_angle_rad": plan.initial_angle_rad if plan.initial_angle_rad is not None else -1.5,
            "torque_limit_nm": cfg.torque_limit_nm,
        }
        if self.can_trace_dir is not None and plan.backend in HARDWARE_BACKENDS:
            trace = self.can_trace_dir / f"session-{session_id}.asc"
            backend_options["trace_path"] = str(trace)
            store.update_config(session_id, can_trace=str(trace))
        try:
            line = self.estop_line
            runner, recorder = prepare_runner(
                store,
                session_id,
                plan,
                backend_options,
                loop_in_process=self.loop_in_process,
                estop=LineEstop(line, presses_before) if line is not None else None,
                on_recorder_error=lambda text: self._recorder_failed(session_id, text),
            )
        except BaseException as exc:
            store.finish_session(session_id, SessionStatus.REFUSED, f"start refused: {exc}")
            raise
        try:
            runner.start()
        except StartRefusedError as exc:
            # The row stays, closed with the refusal; a recorder that cannot close it in
            # time leaves it open, and the next start marks it aborted.
            recorder.refuse(f"start refused: {exc}")
            recorder.join(5.0)
            raise ConflictError(f"start refused: {exc}") from None
        store.mark_running(session_id)
        gain_limits = cfg.controller.gain_limits if cfg.controller is not None else None
        active = ActiveSession(session_id, runner, recorder, subject, plan, gain_limits, cfg.trajectory)
        self._active = active
        if self.estop_line is not None:
            self.estop_line.session_id = session_id
        log.info("session %d started (%s, %s)", session_id, cfg.kind, plan.backend)
        return active

    def _recorder_failed(self, session_id: int, text: str) -> None:
        active = self._active
        if active is not None and active.id == session_id:
            active.runner.fault(f"recorder failed: {text}")

    def watchdog(self) -> None:
        """Fault the running session when its recorder has failed (called at 50 Hz).

        The recorder also reports a failure through its ``on_error`` callback; this
        covers a failure raised before the runner existed or a callback that was lost.
        """
        a = self._active
        if a is not None and a.recorder.failed.is_set() and a.runner.state == LoopState.RUNNING:
            a.runner.fault(f"recorder failed: {a.recorder.error}")

    def stop_if_running(self, session_id: int, reason: str = "stopped by operator") -> str | None:
        """Ask the session to stop when it is the running one (never blocks); None otherwise."""
        active = self._active
        if active is None or active.id != session_id or active.runner.finished.is_set():
            return None
        active.runner.stop(reason)
        return "stopping"

    def stop(self, session_id: int, reason: str = "stopped by operator") -> str:
        """Ask the running session to stop safely; returns the state after the request.

        Raises:
            NotFoundError: No such session (delegated to the store).
            ConflictError: The session is not the running one.
        """
        active = self._active
        if active is None or active.id != session_id or active.runner.finished.is_set():
            self.store.queries.get_session(session_id)  # 404 when it does not exist at all
            raise ConflictError(f"session {session_id} is not running")
        active.runner.stop(reason)
        return "stopping"

    def estop(self, reason: str = "e-stop (operator)") -> int | None:
        """Emergency stop of whatever runs (acts at the next tick); idempotent."""
        self._estops += 1
        active = self._active
        if active is not None and not active.runner.finished.is_set():
            active.runner.estop(reason)
            return active.id
        return None

    def update_limits(
        self,
        session_id: int,
        gain_limits: Mapping[str, float] | None = None,
        safety: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Change some gain and/or safety limits of the running session (next tick).

        Raises:
            ConflictError: The session is not running.
            ParameterError: A limit is refused (its field, e.g. ``gain_limits.kp_max``).
        """
        active = self._active
        if active is None or active.id != session_id or active.runner.state != LoopState.RUNNING:
            self.store.queries.get_session(session_id)
            raise ConflictError(f"session {session_id} is not running")
        if active.trajectory is None or active.gain_limits is None:
            raise ConflictError(f"session {session_id} is a pendulum test: its limits are set by its protocol")
        with self._limits_lock:  # each change merges onto the one before it
            return apply_limits(active, gain_limits, safety)

    # ----- state -------------------------------------------------------------------------

    @property
    def active(self) -> ActiveSession | None:
        """The running session, or the last one (None before the first)."""
        return self._active

    @property
    def busy(self) -> bool:
        """True while a session runs or its recorder is still closing it."""
        a = self._active
        return a is not None and not (a.runner.finished.is_set() and a.recorder.finished.is_set())

    def state(self) -> str:
        """``idle``, ``running``, ``stopping``, ``faulted`` or ``estopped`` (the last two until the next start)."""
        a = self._active
        if a is None:
            return "idle"
        if not a.runner.finished.is_set():
            return "running" if a.runner.state == LoopState.RUNNING else "stopping"
        if not a.recorder.finished.is_set():
            return "stopping"
        if a.runner.outcome in (Outcome.FAULTED, Outcome.ESTOPPED):
            return str(a.runner.outcome)
        return "idle"

    def refresh_timing(self) -> dict[str, Any]:
        """Recompute the loop's timing statistics (about 1 Hz; cheap, see ``DeadlinePacer``)."""
        a = self._active
        self._timing = a.runner.timing().as_dict() if a is not None else {}
        return self._timing

    def live_state(self) -> dict[str, Any]:
        """The live state (status and telemetry): cheap, reads the runner's snapshot."""
        a = self._active
        state = self.state()
        out: dict[str, Any] = {"state": state, "session_id": a.id if a else None}
        if a is None:
            out.update(flags=0, gain_limits_active=[], reason="", rmse_rad=None, dropped_samples=0)
            out.update(exercise_end_t_s=None, at_assistance_limit=False)
            out["ending"] = None
            return out
        snap = a.runner.snapshot()
        flags = int(snap.get("flags", 0))
        for name in ("t_s", "q_des_rad", "q_rad", "qd_rad_s", "error_rad", "tau_nm", "kp", "ki", "kd"):
            out[name] = finite_or_none(snap.get(name))
        out["flags"] = flags
        out["at_assistance_limit"] = bool(flags & SampleFlag.TORQUE_SATURATED)
        out["gain_limits_active"] = gain_limit_names(flags)
        out["reason"] = snap.get("reason") or snap.get("safety_reason") or ""
        out["rmse_rad"] = finite_or_none(a.recorder.summary.rmse_rad)
        out["exercise_end_t_s"] = finite_or_none(snap.get("exercise_end_t_s"))
        out["ending"] = str(a.runner.outcome) if state not in ("running", "stopping") and a.runner.outcome else None
        out["dropped_samples"] = int(snap.get("dropped_samples", 0))
        out["recorder_ok"] = not a.recorder.failed.is_set()
        return out

    @property
    def timing(self) -> dict[str, Any]:
        """The timing statistics last computed by :meth:`refresh_timing`."""
        return self._timing

    # ----- shutdown ------------------------------------------------------------------------

    def request_shutdown(self) -> None:
        """Refuse new starts and ask a running session to stop (never blocks: signal handlers)."""
        self._closed = True
        a = self._active
        if a is not None and not a.runner.finished.is_set():
            a.runner.stop(SHUTDOWN_REASON)

    def shutdown(self, timeout_s: float = 15.0) -> None:
        """Stop a running session (wind-down, status ``stopped``) and wait for its row to close."""
        with self._start_lock:
            self._closed = True
        a = self._active
        if a is None:
            return
        if not a.runner.finished.is_set():
            log.info("shutdown: stopping session %d", a.id)
            a.runner.stop(SHUTDOWN_REASON)
            if not a.runner.join(timeout_s):
                a.runner.estop(f"{SHUTDOWN_REASON}: the wind-down took longer than {timeout_s:g} s")
                a.runner.join(1.0)
        deadline = time.monotonic() + timeout_s
        if not a.recorder.join(max(0.1, deadline - time.monotonic())):
            a.recorder.request_stop()
            a.recorder.join(2.0)
