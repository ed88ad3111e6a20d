"""Store records to the API's JSON shapes (see docs/api.md)."""

from __future__ import annotations

from typing import Any

from fastapi.exceptions import RequestValidationError

from server.build import subject_params
from sessions.models import EventRecord, SessionInfo, Subject
from sessions.storage.clinical_reads import LastSession
from sessions.wording import ending, event_text


def subject_out(record: Subject, last: LastSession | None = None) -> dict[str, Any]:
    """A subject with its derived plant and limits (None when its values are incomplete) and last session."""
    out = record.to_dict()
    out["last_session"] = last.to_dict() if last is not None else None
    try:
        params = subject_params(record.code, record.body_mass_kg, record.height_m, record.plant_overrides)
    except RequestValidationError:
        out["plant"] = None
        out["limits"] = None
        return out
    out["plant"] = params.plant().paper_symbols()
    out["limits"] = {
        "rom_min_rad": params.rom_min_rad,
        "rom_max_rad": params.rom_max_rad,
        "velocity_limit_rad_s": params.velocity_limit_rad_s,
        "torque_limit_nm": params.torque_limit_nm,
    }
    return out


def session_out(info: SessionInfo) -> dict[str, Any]:
    """A session row with its summary in the API's shape."""
    s = info.summary
    return {
        "id": info.id,
        "uuid": info.uuid,
        "device_id": info.device_id,
        "subject_id": info.subject_id,
        "subject_code": info.subject_code,
        "status": str(info.status),
        "reason": info.reason,
        "controller": info.controller,
        "trajectory_kind": info.trajectory_kind,
        "backend": info.backend,
        "started_at": info.started_at.isoformat() if info.started_at else None,
        "ended_at": info.ended_at.isoformat() if info.ended_at else None,
        "duration_s": info.duration_s,
        "config": info.config,
        "summary": {
            "n_samples": s.n_samples,
            "rmse_rad": s.rmse_rad,
            "max_abs_error_rad": s.max_abs_error_rad,
            "max_abs_torque_nm": s.max_abs_torque_nm,
            "gain_limit_time_s": {"kp": s.kp_limit_s, "ki": s.ki_limit_s, "kd": s.kd_limit_s},
            "timing": info.timing,
        },
        "ending": ending(str(info.status), info.reason),
    }


def event_out(event: EventRecord) -> dict[str, Any]:
    """An event (``wall_time`` in Unix seconds; ``text``: the event in words)."""
    return {
        "tick": event.tick,
        "t_s": event.t_s,
        "kind": str(event.kind),
        "reason": event.reason,
        "data": event.data,
        "wall_time": event.wall_time_s,
        "text": event_text(str(event.kind), event.reason, event.data),
    }
