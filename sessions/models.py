"""Typed records the store returns (frozen dataclasses with a ``to_dict`` for JSON)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np

from control_core.contract import EventKind, finite_or_none
from sessions.status import SessionStatus
from sessions.storage.layout import ChunkStats, rmse


@dataclass(frozen=True, slots=True)
class SessionSummary:
    """Summary metrics of a session's exercise (samples of the wind-down and of a safe stop are left out).

    Attributes:
        n_samples: Samples recorded.
        rmse_rad: RMS of ``q_des_rad - q_rad`` over the samples where it is finite
            (None without samples).
        max_abs_error_rad: Largest ``|q_des_rad - q_rad|`` (None without samples).
        max_abs_torque_nm: Largest ``|tau_nm|`` (None without samples).
        kp_limit_s: Time with the KP_LIMIT flag set (samples times the period).
        ki_limit_s: Same for KI_LIMIT.
        kd_limit_s: Same for KD_LIMIT.
    """

    n_samples: int = 0
    rmse_rad: float | None = None
    max_abs_error_rad: float | None = None
    max_abs_torque_nm: float | None = None
    kp_limit_s: float = 0.0
    ki_limit_s: float = 0.0
    kd_limit_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "n_samples": self.n_samples,
            "rmse_rad": self.rmse_rad,
            "max_abs_error_rad": self.max_abs_error_rad,
            "max_abs_torque_nm": self.max_abs_torque_nm,
            "kp_limit_s": self.kp_limit_s,
            "ki_limit_s": self.ki_limit_s,
            "kd_limit_s": self.kd_limit_s,
        }


@dataclass(slots=True)
class SummaryAccumulator:
    """Running totals of :class:`ChunkStats`; :meth:`summary` gives the metrics.

    Not thread-safe: one recorder thread adds; others read :meth:`summary` snapshots
    (each field is replaced atomically, so a reader sees a slightly stale total).
    """

    period_s: float
    n: int = 0
    err_n: int = 0
    err_sq_sum_rad2: float = 0.0
    max_abs_err_rad: float = 0.0
    max_abs_tau_nm: float = 0.0
    n_kp_limit: int = 0
    n_ki_limit: int = 0
    n_kd_limit: int = 0

    def add(self, stats: ChunkStats) -> None:
        """Fold one chunk in."""
        self.n += stats.n
        self.err_n += stats.err_n
        self.err_sq_sum_rad2 += stats.err_sq_sum_rad2
        self.max_abs_err_rad = max(self.max_abs_err_rad, stats.max_abs_err_rad)
        self.max_abs_tau_nm = max(self.max_abs_tau_nm, stats.max_abs_tau_nm)
        self.n_kp_limit += stats.n_kp_limit
        self.n_ki_limit += stats.n_ki_limit
        self.n_kd_limit += stats.n_kd_limit

    def summary(self) -> SessionSummary:
        """The metrics so far."""
        error = rmse(self.err_sq_sum_rad2, self.err_n)
        return SessionSummary(
            n_samples=self.n,
            rmse_rad=None if math.isnan(error) else error,
            max_abs_error_rad=self.max_abs_err_rad if self.err_n else None,
            max_abs_torque_nm=self.max_abs_tau_nm if self.n else None,
            kp_limit_s=self.n_kp_limit * self.period_s,
            ki_limit_s=self.n_ki_limit * self.period_s,
            kd_limit_s=self.n_kd_limit * self.period_s,
        )


def _iso(moment: datetime | None) -> str | None:
    return None if moment is None else moment.isoformat()


@dataclass(frozen=True, slots=True)
class Subject:
    """A pseudonymous subject (a code, never a name)."""

    id: int
    code: str
    body_mass_kg: float | None
    height_m: float | None
    plant_overrides: dict[str, Any]
    notes: str
    created_at: datetime
    affected_side: str = ""
    """``left``, ``right``, ``both`` or empty (not given)."""
    diagnosis: str = ""
    uuid: str | None = None
    """Global id (the same on every device and in the clinic database)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "id": self.id,
            "uuid": self.uuid,
            "code": self.code,
            "body_mass_kg": self.body_mass_kg,
            "height_m": self.height_m,
            "plant_overrides": dict(self.plant_overrides),
            "notes": self.notes,
            "created_at": _iso(self.created_at),
            "affected_side": self.affected_side,
            "diagnosis": self.diagnosis,
        }


@dataclass(frozen=True, slots=True)
class SessionInfo:
    """One session's row: what ran, how it ended, its summary.

    ``duration_s`` is the session time covered by the samples (last minus first
    ``t_s`` plus one period), or the wall-clock time when no sample was recorded; None
    while running.
    """

    id: int
    subject_id: int | None
    subject_code: str | None
    status: SessionStatus
    reason: str
    controller: str | None
    trajectory_kind: str | None
    backend: str | None
    software_version: str | None
    period_s: float
    started_at: datetime
    ended_at: datetime | None
    duration_s: float | None
    summary: SessionSummary
    timing: dict[str, Any]
    config: dict[str, Any] = field(repr=False)
    uuid: str | None = None
    """Global id (the same on the device and in the clinic database)."""
    device_id: str | None = None
    """The device that recorded it."""

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "id": self.id,
            "uuid": self.uuid,
            "device_id": self.device_id,
            "subject_id": self.subject_id,
            "subject_code": self.subject_code,
            "status": str(self.status),
            "reason": self.reason,
            "controller": self.controller,
            "trajectory_kind": self.trajectory_kind,
            "backend": self.backend,
            "software_version": self.software_version,
            "period_s": self.period_s,
            "started_at": _iso(self.started_at),
            "ended_at": _iso(self.ended_at),
            "duration_s": self.duration_s,
            "summary": self.summary.to_dict(),
            "timing": self.timing,
            "config": self.config,
        }


@dataclass(frozen=True, slots=True)
class EventRecord:
    """A stored event. ``kind`` is an :class:`EventKind` when known, else the text."""

    id: int
    session_id: int
    kind: EventKind | str
    tick: int
    t_s: float
    reason: str
    data: dict[str, Any]
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "id": self.id,
            "session_id": self.session_id,
            "kind": str(self.kind),
            "tick": self.tick,
            "t_s": self.t_s,
            "reason": self.reason,
            "data": self.data,
            "wall_time_s": self.wall_time_s,
        }


@dataclass(frozen=True, slots=True)
class SampleColumns:
    """Sample arrays by field name, all of one length.

    Full-resolution windows hold every :data:`SAMPLE_FIELDS` name (``tick`` and
    ``flags`` int64, the rest float64; float32-stored values are widened exactly).

    Decimated results (``decimated`` true) hold ``tick``, ``t_s``, ``flags`` and the
    fields of :data:`sessions.storage.overview.OVERVIEW_FIELDS`, two points per bucket: see
    :meth:`sessions.reader.SessionReader.get_samples_decimated`.

    Attributes:
        columns: The arrays.
        decimated: True when the points are bucket minima/maxima, not samples.
        source_samples: Samples the points were computed from.
    """

    columns: dict[str, np.ndarray]
    decimated: bool = False
    source_samples: int = 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["tick"]) if self.columns else 0

    def to_lists(self) -> dict[str, list[Any]]:
        """Plain-JSON form: lists, NaN as None."""
        return {name: finite_or_none(values) for name, values in self.columns.items()}


@dataclass(frozen=True, slots=True)
class Protocol:
    """A saved exercise: the settings of a session start, one patient's or shared.

    Attributes:
        settings: The body of ``POST /api/sessions`` without ``subject_id`` (controller,
            trajectory, safety, backend, wearer, fade-in), as given.
        subject_id: The patient it belongs to; None when shared by every patient.
        uuid: Its global id (the same on every device and in the clinic database).
    """

    id: int
    name: str
    subject_id: int | None
    description: str
    settings: dict[str, Any]
    created_at: datetime
    updated_at: datetime
    uuid: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "id": self.id,
            "name": self.name,
            "subject_id": self.subject_id,
            "description": self.description,
            "settings": self.settings,
            "created_at": _iso(self.created_at),
            "updated_at": _iso(self.updated_at),
            "uuid": self.uuid,
        }


@dataclass(frozen=True, slots=True)
class SessionNotes:
    """What the therapist writes about a session: a note, the patient's ratings, initials.

    Attributes:
        borg_cr10: Perceived effort on Borg's CR10 scale (0-10), None when not asked.
        pain_nrs: Pain on the 0-10 numeric rating scale, None when not asked.
        updated_at: Last change (None: nothing written yet).
    """

    session_id: int
    note: str = ""
    borg_cr10: float | None = None
    pain_nrs: int | None = None
    therapist_initials: str = ""
    updated_at: datetime | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "session_id": self.session_id,
            "note": self.note,
            "borg_cr10": self.borg_cr10,
            "pain_nrs": self.pain_nrs,
            "therapist_initials": self.therapist_initials,
            "updated_at": _iso(self.updated_at),
        }


@dataclass(frozen=True, slots=True)
class SessionMetrics:
    """Progress measures of one session over its exercise samples (None without any).

    Attributes:
        exercise_samples: Samples of the exercise (fade-in, wind-down, safe stop left out).
        q_min_rad, q_max_rad: The knee angle's range reached.
        peak_abs_torque_nm, mean_abs_torque_nm: Assistance torque, largest and mean |tau|.
        final_kp, final_ki, final_kd: The gains at the last exercise sample (for the
            adaptive laws: the adapted gains at the end).
    """

    exercise_samples: int = 0
    q_min_rad: float | None = None
    q_max_rad: float | None = None
    peak_abs_torque_nm: float | None = None
    mean_abs_torque_nm: float | None = None
    final_kp: float | None = None
    final_ki: float | None = None
    final_kd: float | None = None

    @property
    def rom_rad(self) -> float | None:
        """The range of motion reached (``q_max_rad - q_min_rad``)."""
        if self.q_min_rad is None or self.q_max_rad is None:
            return None
        return self.q_max_rad - self.q_min_rad

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (with ``rom_rad``)."""
        return {
            "exercise_samples": self.exercise_samples,
            "q_min_rad": self.q_min_rad,
            "q_max_rad": self.q_max_rad,
            "rom_rad": self.rom_rad,
            "peak_abs_torque_nm": self.peak_abs_torque_nm,
            "mean_abs_torque_nm": self.mean_abs_torque_nm,
            "final_kp": self.final_kp,
            "final_ki": self.final_ki,
            "final_kd": self.final_kd,
        }
