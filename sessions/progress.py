"""A patient's progress over sessions: one point per session, the series to plot, extra measures.

:func:`progress_answer` builds the JSON of ``GET /api/subjects/{id}/progress`` and the
data of the progress report from :meth:`~sessions.reader.SessionReader.progress`.

Other measures (the passive dynamics of the pendulum test: R², stiffness K, damping B,
reflex threshold...) join through :data:`ExtraSeriesSource`: a function of the reader,
the patient and the entries that returns extra series in the shape of :class:`ExtraSeries`.
The server keeps a list of them (``app.state.progress_sources``); each series is shown in
the page's "Passive dynamics" part and in the report.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NotRequired, TypedDict

from control_core.angles import deg_or_none, flexion_deg
from control_core.runtime.config import PENDULUM_KIND
from sessions.storage.clinical_reads import ProgressEntry


class SeriesPoint(TypedDict):
    """One value of a series: the session it belongs to, its start, the value, and (when the
    value is an estimate) the half-width of its 95 % interval, in the series' unit."""

    session_id: int
    started_at: str
    value: float | None
    half_width_95: NotRequired[float | None]


class ExtraSeries(TypedDict):
    """A series other code adds to a patient's progress.

    ``group`` names the part of the page and report it goes in (``passive_dynamics``
    for the pendulum test's measures); ``unit`` is shown with the values.
    """

    key: str
    label: str
    unit: str
    group: str
    points: list[SeriesPoint]


ExtraSeriesSource = Callable[[Any, int, Sequence[ProgressEntry]], list[ExtraSeries]]
"""``source(reader, subject_id, entries) -> series`` (the reader: ``store.queries``)."""

SERIES: tuple[tuple[str, str, str, str], ...] = (
    ("rom_deg", "Range of motion reached", "°", "motion"),
    ("max_flexion_deg", "Largest flexion", "°", "motion"),
    ("min_flexion_deg", "Smallest flexion", "°", "motion"),
    ("rmse_deg", "Tracking error (RMSE)", "°", "tracking"),
    ("peak_torque_nm", "Peak assistance torque", "N·m", "torque"),
    ("mean_torque_nm", "Mean assistance torque", "N·m", "torque"),
    ("final_kp", "Kp at the end", "N·m/rad", "gains"),
    ("final_ki", "Ki at the end", "N·m/(rad·s)", "gains"),
    ("final_kd", "Kd at the end", "N·m·s/rad", "gains"),
)
"""``(key, label, unit, group)`` of each built-in series (angles in degrees, as plotted)."""


def point_of(entry: ProgressEntry) -> dict[str, Any]:
    """One session's point: its record in short, its measures (SI and the plotted degrees), its notes.

    A pendulum test is no exercise: its swing is not a range of motion reached, and it
    tracks nothing. Its point (``exercise`` false) has none of the :data:`SERIES`; its
    measures are the passive dynamics, among the extra series.
    """
    s, m, n = entry.session, entry.metrics, entry.notes
    protocol = s.config.get("protocol") or {}
    point = {
        "session_id": s.id,
        "uuid": s.uuid,
        "device_id": s.device_id,
        "started_at": s.started_at.isoformat(),
        "status": str(s.status),
        "controller": s.controller,
        "trajectory_kind": s.trajectory_kind,
        "protocol": protocol.get("name"),
        "duration_s": s.duration_s,
        "rmse_rad": s.summary.rmse_rad,
        **m.to_dict(),
        "rom_deg": deg_or_none(m.rom_rad),
        "max_flexion_deg": None if m.q_min_rad is None else flexion_deg(m.q_min_rad),
        "min_flexion_deg": None if m.q_max_rad is None else flexion_deg(m.q_max_rad),
        "rmse_deg": deg_or_none(s.summary.rmse_rad),
        "peak_torque_nm": m.peak_abs_torque_nm,
        "mean_torque_nm": m.mean_abs_torque_nm,
        "borg_cr10": n.borg_cr10,
        "pain_nrs": n.pain_nrs,
        "note": n.note,
        "therapist_initials": n.therapist_initials,
        "exercise": s.trajectory_kind != PENDULUM_KIND,
    }
    if not point["exercise"]:
        point.update(dict.fromkeys((key for key, *_ in SERIES), None))
    return point


def progress_answer(
    subject: dict[str, Any], entries: Sequence[ProgressEntry], extra: Sequence[ExtraSeries] = ()
) -> dict[str, Any]:
    """The progress JSON: ``subject``, ``points`` (one per session, oldest first), ``series``, ``extra_series``."""
    points = [point_of(e) for e in entries]
    series = [{"key": key, "label": label, "unit": unit, "group": group} for key, label, unit, group in SERIES]
    return {"subject": subject, "points": points, "series": series, "extra_series": list(extra)}
