"""A session's record and its start: the configuration it records, its runner (the loop in a control
process of its own, or in a thread here) and its recorder."""

from __future__ import annotations

import queue
from collections.abc import Callable
from typing import Any

from control_core.actuators.profile import DeviceProfile
from control_core.actuators.registry import HARDWARE_BACKENDS, UnknownBackendError, create_actuator, torque_capacity_nm
from control_core.planner import RunPlan
from control_core.runtime.commands import EstopSignal
from control_core.runtime.interface import Runner
from control_core.runtime.process_runner import ProcessSessionRunner
from control_core.runtime.runner import SessionRunner
from control_core.runtime.sinks import SAMPLE_QUEUE_SIZE
from control_core.runtime.timing import freeze_heap
from control_core.subject import SubjectParams
from control_core.validation import ParameterError
from sessions.errors import ConflictError
from sessions.models import Subject
from sessions.plant_models import SubjectModel
from sessions.recorder import Recorder
from sessions.store import SessionStore


def backend_options(
    backend: str, subject: SubjectParams, device: DeviceProfile, can_options: dict[str, Any]
) -> dict[str, Any]:
    """The backend's options for a session of ``subject``: the leg, the device's profile, the bus
    (``can-emulated``: its motor in a process of its own)."""
    options: dict[str, Any] = {"plant": subject.plant()}
    if backend in HARDWARE_BACKENDS:
        options.update(device.driver_options())
    if backend == "can":
        options.update(can_options)
    if backend == "can-emulated":
        options["motor_process"] = True  # a motor has its own processor: not the loop's interpreter
    return options


def stored_subject(record: Subject) -> SubjectParams:
    """The leg of a stored subject: its anthropometry and its current overrides."""
    return SubjectParams(
        code=record.code,
        body_mass_kg=record.body_mass_kg or 0.0,
        height_m=record.height_m or 0.0,
        **record.plant_overrides,
    )


def backend_capacity_nm(backend: str, options: dict[str, Any]) -> float:
    """The torque the backend can give at the joint with ``options``.

    Raises:
        ParameterError: At ``backend``: no such backend, or options it cannot be built with.
    """
    try:
        return torque_capacity_nm(backend, **options)
    except (ValueError, UnknownBackendError) as exc:
        raise ParameterError("backend", str(exc)) from None


def session_config(
    plan: RunPlan,
    model: SubjectModel,
    subject: SubjectParams,
    device: DeviceProfile | None,
    can_options: dict[str, Any],
) -> dict[str, Any]:
    """The configuration a session records: the plan's, the model it runs with, the device's calibration and bus."""
    config = dict(plan.config_json)
    config["model"] = {
        "version": model.version,
        "provenance": model.provenance,
        "since": model.created_at.isoformat(),
        "plant": subject.plant().paper_symbols(),
    }
    if device is not None:
        config["device"] = device.to_dict()  # the calibration it ran with
        if plan.backend == "can":
            config["bus"] = dict(can_options)
    return config


def prepare_runner(
    store: SessionStore,
    session_id: int,
    plan: RunPlan,
    backend_options: dict[str, Any],
    *,
    loop_in_process: bool,
    estop: EstopSignal | None,
    on_recorder_error: Callable[[str], None],
) -> tuple[Runner, Recorder]:
    """The session's runner (in a control process, or a thread here) and its recorder, started.

    Raises:
        ConflictError: The actuator could not be created (in-thread loop).
    """
    cfg = plan.run_config
    samples: queue.Queue[Any] = queue.Queue(maxsize=SAMPLE_QUEUE_SIZE)
    events: queue.Queue[Any] = queue.Queue()
    runner: Runner
    actuator = None
    if loop_in_process:
        runner = ProcessSessionRunner(
            plan.backend, backend_options, cfg, sample_queue=samples, event_queue=events, estop=estop
        )
    else:
        try:
            actuator = create_actuator(plan.backend, **backend_options)
        except Exception as exc:
            raise ConflictError(f"actuator {plan.backend!r} could not be created: {exc}") from None
        runner = SessionRunner(actuator, cfg, sample_queue=samples, event_queue=events, estop=estop)
    recorder = Recorder(store, session_id, samples, events, on_error=on_recorder_error)
    try:
        recorder.start()
    except Exception:
        if actuator is not None:
            actuator.stop()
        raise
    if actuator is not None:
        freeze_heap()
    return runner, recorder
