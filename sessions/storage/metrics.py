"""A session's progress measures from its samples, and their row in ``session_metrics``.

The measures cover the exercise only: samples flagged ``FADE_IN`` (the leg brought from
its start angle onto the trajectory), ``WIND_DOWN`` or ``SAFE_STOP`` are left out, so
the range of motion is the one the exercise reached, not the leg's start posture.
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from control_core.contract import ANALOG_FIELDS, EXERCISE_EXCLUDED, SampleFlag
from sessions.models import SessionMetrics
from sessions.storage.layout import ChunkColumns

_LEFT_OUT = int(EXERCISE_EXCLUDED | SampleFlag.FADE_IN)
_Q = ANALOG_FIELDS.index("q_rad")
_TAU = ANALOG_FIELDS.index("tau_nm")
_GAINS = [ANALOG_FIELDS.index(g) for g in ("kp", "ki", "kd")]

METRIC_COLUMNS = (
    "exercise_samples, q_min_rad, q_max_rad, peak_abs_torque_nm, mean_abs_torque_nm, final_kp, final_ki, final_kd"
)


@dataclass(slots=True)
class _Totals:
    n: int = 0
    q_min: float = math.inf
    q_max: float = -math.inf
    tau_n: int = 0
    tau_sum: float = 0.0
    tau_peak: float = 0.0
    last_gains: tuple[float, float, float] | None = None


def metrics_of(chunks: Iterable[ChunkColumns]) -> SessionMetrics:
    """The measures over ``chunks`` (in tick order), one chunk in memory at a time."""
    totals = _Totals()
    for cols in chunks:
        keep = (cols.flags.astype(np.int64) & _LEFT_OUT) == 0
        if not keep.any():
            continue
        totals.n += int(keep.sum())
        q = cols.analog[_Q, keep].astype(np.float64)
        q = q[np.isfinite(q)]
        if len(q):
            totals.q_min = min(totals.q_min, float(q.min()))
            totals.q_max = max(totals.q_max, float(q.max()))
        tau = np.abs(cols.analog[_TAU, keep].astype(np.float64))
        tau = tau[np.isfinite(tau)]
        if len(tau):
            totals.tau_n += len(tau)
            totals.tau_sum += float(tau.sum())
            totals.tau_peak = max(totals.tau_peak, float(tau.max()))
        last = int(np.flatnonzero(keep)[-1])
        kp, ki, kd = (float(cols.analog[i, last]) for i in _GAINS)
        totals.last_gains = (kp, ki, kd)
    return _metrics(totals)


def _metrics(t: _Totals) -> SessionMetrics:
    def finite(x: float) -> float | None:
        return x if math.isfinite(x) else None

    gains = t.last_gains or (math.nan, math.nan, math.nan)
    return SessionMetrics(
        exercise_samples=t.n,
        q_min_rad=finite(t.q_min),
        q_max_rad=finite(t.q_max),
        peak_abs_torque_nm=t.tau_peak if t.tau_n else None,
        mean_abs_torque_nm=t.tau_sum / t.tau_n if t.tau_n else None,
        final_kp=finite(gains[0]),
        final_ki=finite(gains[1]),
        final_kd=finite(gains[2]),
    )


def metrics_from_row(row: tuple[Any, ...]) -> SessionMetrics:
    """A ``session_metrics`` row (in :data:`METRIC_COLUMNS` order) as the record."""
    n, *values = row
    floats = [None if v is None else float(v) for v in values]
    return SessionMetrics(int(n), *floats)


def write_metrics(conn: sqlite3.Connection, session_id: int, metrics: SessionMetrics) -> None:
    """Store (or replace) a session's measures."""
    m = metrics
    conn.execute(
        f"INSERT OR REPLACE INTO session_metrics (session_id, {METRIC_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            session_id,
            m.exercise_samples,
            m.q_min_rad,
            m.q_max_rad,
            m.peak_abs_torque_nm,
            m.mean_abs_torque_nm,
            m.final_kp,
            m.final_ki,
            m.final_kd,
        ),
    )
