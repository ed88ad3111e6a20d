"""Identification of recorded sessions, in a background thread of the server.

Never in the control process: a fit takes up to a few seconds of CPU, and the control
loop must not share it. :class:`IdentificationService` identifies pendulum tests
(:meth:`~IdentificationService.start`) and tracking sessions alone
(:meth:`~IdentificationService.start_tracking`). Both check a request at once, record
the identification as ``running`` and run the fit on the one worker thread, which
records ``done`` with the result, ``refused`` with the reason (``cannot identify:
...``), or ``failed``.

- A pendulum test is checked while the caller waits: a session still running, aborted
  by an e-stop or a fault, not a pendulum test, a trace cut by the range of motion,
  flat or saturated are answered at once.
- A tracking session is refused at once while it runs or when it is a pendulum test;
  what its samples allow (too short, aborted by a safe stop, saturated torque, a fit
  that does not describe them) is the core's to say: the identification ends
  ``refused`` with its reason.

Accepting a ``done`` identification changes the subject's overrides and adds a model
version ``identified from session N on <date>`` (``identified from tracking session
N on <date>`` for a tracking session), after checking that the values are within what
a subject may have.

At shutdown the running fit is asked to stop (it stops at its next simulation: within
a second on a quiet machine, 3.6 s beside two CPU-bound programs) and is recorded
``failed``, "the server stopped during the fit". A fit of a
two-minute tracking session took 90 s; waited for, it held the server's exit that long.

Concurrency: every public method may be called from any thread (the routes' thread
pool); fits run one at a time.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Any

from control_core.identification.errors import IdentificationCancelledError, IdentificationError
from control_core.runtime.config import PENDULUM_KIND
from server.build import subject_params
from server.errors import BusyError, ConflictError, UnavailableError, field_error
from server.schemas.pendulum import IdentifyBody, TrackingIdentifyBody
from sessions.errors import StoreError
from sessions.models import SessionInfo
from sessions.plant_models import IdentificationRecord, IdentificationStatus, SubjectModel, identified_provenance
from sessions.reports.pendulum import PendulumRecord, analyse, out_of_range, precheck
from sessions.reports.tracking import TRACKING_SOURCE, analyse_tracking
from sessions.status import OPEN_STATUSES, SessionStatus
from sessions.store_roles import HistoryStore, IdentificationWriter, StoreRoles

log = logging.getLogger("orthosis.server")

_REFUSED_STATUSES = {
    SessionStatus.ESTOPPED: "the test was e-stopped",
    SessionStatus.FAULTED: "the test ended in a fault",
    SessionStatus.ABORTED: "the test was aborted (its process ended)",
    SessionStatus.REFUSED: "the test never started (its start was refused)",
}


def scipy_available() -> bool:
    """Whether the identification can run here (scipy, the ``identify`` extra)."""
    return importlib.util.find_spec("scipy") is not None


def pendulum_session(store: HistoryStore, session_id: int) -> SessionInfo:
    """The session, which must be a pendulum test (404 when missing, 409 otherwise)."""
    info = store.queries.get_session(session_id)
    if info.config.get("kind") != PENDULUM_KIND:
        raise ConflictError(f"session {session_id} is not a pendulum test")
    return info


def tracking_session(store: HistoryStore, session_id: int) -> SessionInfo:
    """The session, which must not be a pendulum test (404 when missing, 409 for a test)."""
    info = store.queries.get_session(session_id)
    if info.config.get("kind") == PENDULUM_KIND:
        raise ConflictError(
            f"session {session_id} is a pendulum test: identify it with "
            f"POST /api/pendulum-tests/{session_id}/identifications"
        )
    return info


def load_record(store: HistoryStore, info: SessionInfo) -> PendulumRecord:
    """The session's configuration and all its samples."""
    samples = store.queries.get_samples_window(info.id, -math.inf, math.inf)
    return PendulumRecord(info.config, dict(samples.columns))


MAX_QUEUED = 4
"""Identifications queued or running at once (each is seconds to minutes of CPU)."""


SHUTDOWN_WAIT_S = 60.0
"""Longest wait at shutdown for the fit that is running to stop (asked to, it stops at its next simulation)."""

STOPPED_REASON = "the server stopped during the fit; ask for the identification again"


class IdentificationService:
    """Starts identifications, runs them on a worker thread, accepts their results.

    Args:
        roles: The server's store, by role (identifications are written where the
            store fills that role; elsewhere they are refused with its reason).
    """

    def __init__(self, roles: StoreRoles, *, max_queued: int = MAX_QUEUED) -> None:
        self.roles = roles
        self.store = roles.history
        self.max_queued = max_queued
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="identify")
        self._pending: set[int] = set()
        """Sessions with an identification queued or running (one each at most)."""
        self._pending_lock = threading.Lock()
        self._idle = threading.Condition()
        self._running = 0
        """Fits running now (0 or 1): shutdown waits for them."""
        self._stopping = threading.Event()
        """Set at shutdown: the running fit stops at its next simulation."""
        failed = roles.identifications.fail_unfinished_identifications() if roles.identifications else 0
        if failed:
            log.warning("%d identification(s) left running by a previous process marked failed", failed)

    def start(self, session_id: int, body: IdentifyBody) -> IdentificationRecord:
        """Check the test and start its identification (it runs in the background).

        Raises:
            NotFoundError: No such session.
            ConflictError: Not a pendulum test, still running, e-stopped, faulted or aborted.
            RequestValidationError: The data cannot be identified (``cannot identify: ...``).
            UnavailableError: scipy is missing.
            ReadOnlyStoreError: The store does not take identifications (read-only, the
                clinic station): its reason.
        """
        info = pendulum_session(self.store, session_id)
        if info.status in OPEN_STATUSES:
            raise ConflictError(f"cannot identify: session {session_id} is still running")
        why = _REFUSED_STATUSES.get(SessionStatus(info.status))
        if why is not None:
            raise ConflictError(f"cannot identify: {why} ({info.reason}); repeat the test")
        if not scipy_available():
            raise UnavailableError("identification needs scipy: install the 'identify' extra")
        self._writer()
        record = load_record(self.store, info)
        try:
            precheck(record, scale=body.scale, trials=body.trials, reflex=body.reflex)
        except IdentificationError as exc:
            raise field_error(("body",), str(exc)) from None
        options = {"source": "pendulum", **body.model_dump()}
        base = self._base_overrides(info)
        job = partial(
            analyse,
            record,
            scale=body.scale,
            reflex=body.reflex,
            trials=body.trials,
            base_overrides=base,
            cancelled=self._stopping.is_set,
        )
        return self._queue(session_id, options, job)

    def start_tracking(self, session_id: int, body: TrackingIdentifyBody) -> IdentificationRecord:
        """Start the identification of a finished tracking session alone (it runs in the background).

        Raises:
            NotFoundError: No such session.
            ConflictError: A pendulum test, or still running.
            UnavailableError: scipy is missing.
            ReadOnlyStoreError: The store does not take identifications (read-only, the
                clinic station): its reason.
        """
        info = tracking_session(self.store, session_id)
        if info.status in OPEN_STATUSES:
            raise ConflictError(f"cannot identify: session {session_id} is still running")
        if not scipy_available():
            raise UnavailableError("identification needs scipy: install the 'identify' extra")
        base = self._base_overrides(info)
        options = {"source": TRACKING_SOURCE, "scale": "tracking session", **body.model_dump()}
        return self._queue(session_id, options, partial(self._tracking_job, info, body.actuator_delay_ticks, base))

    def _queue(
        self, session_id: int, options: dict[str, Any], job: Callable[[], dict[str, Any]]
    ) -> IdentificationRecord:
        """Record the run and queue its job: one per session, :attr:`max_queued` in all.

        Raises:
            BusyError: The session has one queued or running, or the queue is full (429).
        """
        with self._pending_lock:
            if session_id in self._pending:
                raise BusyError(f"an identification of session {session_id} is already queued or running", 5)
            if len(self._pending) >= self.max_queued:
                raise BusyError(f"{self.max_queued} identifications are queued or running; try again shortly", 10)
            self._pending.add(session_id)
        try:
            run = self._writer().start_identification(session_id, options)
            self._pool.submit(self._run_then_release, session_id, run.id, job)
        except BaseException:
            self._release(session_id)
            raise
        return run

    def _release(self, session_id: int) -> None:
        with self._pending_lock:
            self._pending.discard(session_id)

    def _run_then_release(self, session_id: int, run_id: int, job: Callable[[], dict[str, Any]]) -> None:
        with self._idle:
            self._running += 1
        try:
            self._run(run_id, job)
        finally:
            self._release(session_id)
            with self._idle:
                self._running -= 1
                self._idle.notify_all()

    def _tracking_job(self, info: SessionInfo, delay_ticks: int | None, base: dict[str, Any]) -> dict[str, Any]:
        """Read the session's samples and fit (on the worker: a long session takes a while to read)."""
        record = load_record(self.store, info)
        return analyse_tracking(
            record, actuator_delay_ticks=delay_ticks, base_overrides=base, cancelled=self._stopping.is_set
        )

    def _base_overrides(self, info: SessionInfo) -> dict[str, Any]:
        if info.subject_id is None:
            return {}
        return dict(self.store.queries.get_subject(info.subject_id).plant_overrides)

    def _writer(self) -> IdentificationWriter:
        """Where identifications are written (raises the store's refusal where they are not)."""
        return self.roles.need(self.roles.identifications, "identifications")

    def _run(self, run_id: int, job: Callable[[], dict[str, Any]]) -> None:
        writer = self._writer()
        try:
            result = job()
        except IdentificationError as exc:
            writer.finish_identification(run_id, IdentificationStatus.REFUSED, str(exc))
            return
        except IdentificationCancelledError:
            writer.finish_identification(run_id, IdentificationStatus.FAILED, STOPPED_REASON)
            return
        except Exception as exc:
            log.exception("identification %d failed", run_id)
            writer.finish_identification(run_id, IdentificationStatus.FAILED, f"{type(exc).__name__}: {exc}")
            return
        writer.finish_identification(run_id, IdentificationStatus.DONE, result=result)

    def accept(self, identification_id: int) -> SubjectModel:
        """Make a done identification the subject's model.

        Raises:
            NotFoundError: No such identification.
            ConflictError: Not done, accepted already, no subject, or values a subject cannot have.
        """
        run = self.store.queries.get_identification(identification_id)
        if run.status != IdentificationStatus.DONE:
            detail = f" ({run.reason})" if run.reason else ""
            raise ConflictError(f"identification {identification_id} is {run.status}: nothing to accept{detail}")
        if run.subject_id is None:
            raise ConflictError(f"session {run.session_id} has no subject whose model could change")
        overrides = dict(run.result.get("proposed_overrides") or {})
        bad = out_of_range(overrides)
        if bad:
            raise ConflictError(f"cannot accept: {'; '.join(bad)}")
        subject = self.store.queries.get_subject(run.subject_id)
        try:
            subject_params(subject.code, subject.body_mass_kg, subject.height_m, overrides)
        except Exception as exc:
            raise ConflictError(f"cannot accept: the identified values do not make a valid subject: {exc}") from None
        session = self.store.queries.get_session(run.session_id)
        kind = "tracking session" if run.options.get("source") == TRACKING_SOURCE else "session"
        provenance = identified_provenance(run.session_id, session.started_at or run.created_at, kind)
        try:
            return self._writer().accept_identification(identification_id, overrides, provenance)
        except StoreError as exc:
            raise ConflictError(str(exc)) from None

    def wait_idle(self, timeout_s: float = 30.0) -> None:
        """Wait until the fits queued so far have run (for tests and shutdown)."""
        self._pool.submit(lambda: None).result(timeout=timeout_s)

    def shutdown(self, timeout_s: float = SHUTDOWN_WAIT_S) -> bool:
        """Stop taking fits, drop the queued ones, stop a running one and wait for it (up to ``timeout_s``).

        No fit may outlive the server: a fit left running in its thread was inside a
        BLAS call when the process next forked (a PostgreSQL ``pg_ctl`` in the tests),
        and the fork hung for good (OpenBLAS's fork handler waits for its threads).
        The queued fits stay recorded as running and are marked failed at the next
        start. False when the running fit did not end in time (it is logged).
        """
        self._stopping.set()
        self._pool.shutdown(wait=False, cancel_futures=True)
        with self._idle:
            ended = self._idle.wait_for(lambda: self._running == 0, timeout_s)
        if not ended:
            log.warning("an identification was still running %.0f s after the server was asked to stop", timeout_s)
        return ended
