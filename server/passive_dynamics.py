"""A subject's passive dynamics over time, and the versions of its model, as the API returns them.

The series has one entry per pendulum test of the subject that ran to its end or was
stopped (oldest first): the mean relaxation index R2 of its trials (and each trial's),
and, from the test's identification (the accepted one, else the latest done), K, B,
the other parameters and the reflex threshold when a reflex was fitted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from fastapi.exceptions import RequestValidationError

from control_core.identification.intervals import Z_95
from control_core.runtime.config import PENDULUM_KIND
from server.build import subject_params
from server.jobs.identification import load_record
from sessions.plant_models import IdentificationRecord, IdentificationStatus
from sessions.progress import ExtraSeries, SeriesPoint
from sessions.reports.pendulum import trial_summaries
from sessions.status import SessionStatus
from sessions.storage.clinical_reads import ProgressEntry
from sessions.store_roles import HistoryStore

MAX_TESTS = 1000
"""Most tests a series holds (the newest)."""


def model_versions(store: HistoryStore, subject_id: int) -> list[dict[str, Any]]:
    """Every model version with its derived plant (None when its values do not form a subject)."""
    subject = store.queries.get_subject(subject_id)
    versions = store.queries.subject_models(subject_id)
    out = []
    for i, model in enumerate(versions):
        entry = model.to_dict()
        try:
            params = subject_params(subject.code, subject.body_mass_kg, subject.height_m, model.plant_overrides)
            entry["plant"] = params.plant().paper_symbols()
        except RequestValidationError:
            entry["plant"] = None
        entry["current"] = i == len(versions) - 1
        out.append(entry)
    return out


def _chosen(runs: list[IdentificationRecord]) -> IdentificationRecord | None:
    done = [r for r in runs if r.status == IdentificationStatus.DONE]
    accepted = [r for r in done if r.accepted_model_id is not None]
    pool = accepted or done
    return pool[-1] if pool else None


def passive_dynamics(store: HistoryStore, subject_id: int) -> dict[str, Any]:
    """The series of the module docstring."""
    store.queries.get_subject(subject_id)
    by_session: dict[int, list[IdentificationRecord]] = {}
    for run in store.queries.list_identifications(subject_id=subject_id):
        by_session.setdefault(run.session_id, []).append(run)
    sessions = store.queries.list_sessions(subject_id=subject_id, limit=MAX_TESTS)
    tests = [
        s
        for s in reversed(sessions)
        if s.config.get("kind") == PENDULUM_KIND and s.status in (SessionStatus.COMPLETED, SessionStatus.STOPPED)
    ]
    series = []
    for info in tests:
        trials = trial_summaries(load_record(store, info), points=10)
        r2 = [t["indices"]["r2"] for t in trials if t["indices"] is not None]
        entry: dict[str, Any] = {
            "session_id": info.id,
            "started_at": info.started_at.isoformat() if info.started_at else None,
            "r2": sum(r2) / len(r2) if r2 else None,
            "r2_trials": r2,
            "identification_id": None,
            "accepted": False,
            "params": None,
            "reflex_threshold_rad_s": None,
            "reflex_gain_nm_s_rad": None,
            "vaf_percent": None,
            "half_widths_95": {},
            "flags": [],
        }
        chosen = _chosen(by_session.get(info.id, []))
        if chosen is not None:
            ident = chosen.result.get("identification") or {}
            params = dict(ident.get("params") or {})
            errors = ident.get("std_errors") or {}
            entry.update(
                half_widths_95={k: None if errors.get(k) is None else Z_95 * errors[k] for k in params},
                flags=list(ident.get("flags") or []),
            )
            entry.update(
                identification_id=chosen.id,
                accepted=chosen.accepted_model_id is not None,
                params={k: params.get(k) for k in ("J", "tau_g", "A", "B", "K", "q_r")},
                reflex_threshold_rad_s=params.get("reflex_threshold"),
                reflex_gain_nm_s_rad=params.get("reflex_gain"),
                vaf_percent=ident.get("vaf_percent"),
            )
        entry["K"] = (entry["params"] or {}).get("K")
        entry["B"] = (entry["params"] or {}).get("B")
        entry["half_widths_95"]["reflex_threshold_rad_s"] = entry["half_widths_95"].pop("reflex_threshold", None)
        series.append(entry)
    return {"subject_id": subject_id, "series": series}


PER_RAD_TO_PER_DEG = math.pi / 180.0
"""A value per radian (N·m/rad) as the same value per degree (N·m/°)."""

PROGRESS_SERIES: tuple[tuple[str, str, str, str, float], ...] = (
    ("r2", "r2", "Relaxation index R2 (pendulum test)", "", 1.0),
    ("stiffness_nm_per_deg", "K", "Passive stiffness", "N·m/°", PER_RAD_TO_PER_DEG),
    ("damping_nm_s_per_deg", "B", "Passive damping", "N·m·s/°", PER_RAD_TO_PER_DEG),
    ("reflex_threshold_deg_s", "reflex_threshold_rad_s", "Stretch-reflex threshold", "°/s", 1.0 / PER_RAD_TO_PER_DEG),
)
"""The pendulum test's measures in a patient's progress, in a clinician's units (degrees):
key in the progress, key of the series above (SI), label, unit, the factor from SI."""


def progress_series(
    store: HistoryStore, _reader: Any, subject_id: int, _entries: Sequence[ProgressEntry]
) -> list[ExtraSeries]:
    """The passive-dynamics measures as series of a patient's progress (an ``ExtraSeriesSource`` given ``store``)."""
    tests = passive_dynamics(store, subject_id)["series"]
    out: list[ExtraSeries] = []
    for key, source, label, unit, factor in PROGRESS_SERIES:
        points = []
        for t in tests:
            half = t["half_widths_95"].get(source)
            point = SeriesPoint(
                session_id=t["session_id"],
                started_at=t["started_at"] or "",
                value=None if t[source] is None else t[source] * factor,
            )
            point["half_width_95"] = None if half is None else half * factor
            points.append(point)
        if any(p["value"] is not None for p in points):
            out.append(ExtraSeries(key=key, label=label, unit=unit, group="passive_dynamics", points=points))
    return out
