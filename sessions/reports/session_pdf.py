"""The one-page session report to sign: patient, protocol, outcome, summary, plots, notes, events.

Drawn with matplotlib's object API (no pyplot state, safe in a server's threads) and
written by its PDF backend (text stays text: a PDF reader can extract it).
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from control_core.angles import angle_words, flexion_deg_series
from sessions.models import SessionInfo, SessionMetrics, SessionNotes
from sessions.reports.literal_text import literal_text
from sessions.wording import (
    SIDES,
    config_lines,
    duration_words,
    ending,
    span_deg,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

A4_IN = (8.27, 11.69)
MAX_EVENT_LINES = 12


def _fmt(value: float | None, unit: str, digits: int = 1) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}f} {unit}"


def _text_block(
    fig: Figure, x: float, y: float, lines: Sequence[str], *, size: float = 8.5, step: float = 0.0155
) -> float:
    """Write lines from (x, y) downwards in figure coordinates; the y below the last."""
    for line in lines:
        fig.text(x, y, line, fontsize=size, va="top", family="DejaVu Sans")
        y -= step
    return y


def summary_lines(info: SessionInfo, metrics: SessionMetrics) -> list[str]:
    """The summary in words (also used by the page's tests of the report).

    The control law's gains are the engineer's, not the report's: they stay on the
    session's page under "Gains and loop health".
    """
    s = info.summary
    rom = metrics.rom_rad
    lines = [
        f"Duration: {duration_words(info.duration_s)}",
        f"Range of motion reached: {span_deg(rom)}"
        + (
            f" (from {angle_words(metrics.q_max_rad)} to {angle_words(metrics.q_min_rad)})"
            if metrics.q_min_rad is not None
            else ""
        ),
        f"Tracking error (RMSE): {span_deg(s.rmse_rad)}; largest {span_deg(s.max_abs_error_rad)}",
        f"Assistance torque: peak {_fmt(metrics.peak_abs_torque_nm, 'N·m')},"
        f" mean {_fmt(metrics.mean_abs_torque_nm, 'N·m')}",
    ]
    return lines


@literal_text
def session_figure(
    info: SessionInfo,
    notes: SessionNotes,
    events: Sequence[dict[str, Any]],
    samples: dict[str, np.ndarray],
    metrics: SessionMetrics,
    subject: Mapping[str, Any] | None = None,
) -> Figure:
    """The report's page as a figure.

    Args:
        info: The session.
        subject: The patient (``Subject.to_dict()``: its affected side and diagnosis), if known.
        notes: The therapist's notes and ratings.
        events: The events as the API gives them (with ``t_s`` and ``text``).
        samples: Decimated columns (``t_s``, ``q_des_rad``, ``q_rad``, ``tau_nm``).
        metrics: The session's progress measures.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4_IN)
    end = ending(str(info.status), info.reason)
    protocol = (info.config.get("protocol") or {}).get("name") or "—"
    fig.text(0.06, 0.965, "Knee orthosis — session report", fontsize=15, weight="bold", va="top")
    side = SIDES.get(str((subject or {}).get("affected_side") or ""), "—")
    diagnosis = textwrap.shorten(str((subject or {}).get("diagnosis") or "—"), 70, placeholder="…")
    head = [
        f"Patient: {info.subject_code or '—'}     Session #{info.id}     {info.started_at.strftime('%Y-%m-%d %H:%M')}",
        f"Affected: {side}     Diagnosis: {diagnosis}",
        f"Protocol: {protocol}",
        f"Outcome: {end['title']}" + (f" — {end['detail']}" if end["detail"] else ""),
    ]
    y = _text_block(fig, 0.06, 0.935, head, size=10, step=0.019)
    settings = [f"{line['label']}: {line['value']}" for line in config_lines(info.config) if not line["engineering"]]
    y = _text_block(fig, 0.06, y - 0.005, [*summary_lines(info, metrics), *settings[:6]], size=8.5)
    _plots(fig, samples, top=y - 0.01)
    y = 0.385
    fig.text(0.06, y, "Notes and ratings", fontsize=10, weight="bold", va="top")
    ratings = (
        f"Effort (Borg CR10): {'—' if notes.borg_cr10 is None else f'{notes.borg_cr10:g}'}     "
        f"Pain (0-10): {'—' if notes.pain_nrs is None else notes.pain_nrs}     "
        f"Therapist: {notes.therapist_initials or '—'}"
    )
    note_lines = textwrap.wrap(notes.note, 110)[:5] or ["(no note)"]
    y = _text_block(fig, 0.06, y - 0.02, [ratings, *note_lines])
    fig.text(0.06, y - 0.005, "Events", fontsize=10, weight="bold", va="top")
    lines = [f"{e.get('t_s', 0.0):7.2f} s  {e.get('text', '')}" for e in events]
    if len(lines) > MAX_EVENT_LINES:
        lines = [*lines[: MAX_EVENT_LINES - 2], f"… {len(lines) - MAX_EVENT_LINES + 1} more", lines[-1]]
    _text_block(fig, 0.06, y - 0.025, [textwrap.shorten(line, 120) for line in lines], size=8)
    fig.text(0.06, 0.045, "Signature: ______________________________     Date: ______________", fontsize=10)
    return fig


def _plots(fig: Figure, samples: dict[str, np.ndarray], *, top: float) -> None:
    t = np.asarray(samples.get("t_s", []), dtype=float)
    height = max(0.1, (top - 0.42) / 2 - 0.03)
    ax1 = fig.add_axes((0.1, top - height, 0.84, height))
    ax2 = fig.add_axes((0.1, top - 2 * height - 0.045, 0.84, height), sharex=ax1)
    if len(t):
        ax1.plot(t, flexion_deg_series(samples["q_des_rad"]), "--", color="0.45", lw=1, label="target")
        ax1.plot(t, flexion_deg_series(samples["q_rad"]), color="#1f5fa8", lw=1.2, label="knee")
        ax2.plot(t, np.asarray(samples["tau_nm"], dtype=float), color="#2e7d32", lw=1)
        ax1.legend(loc="upper right", fontsize=7)
    ax1.set_ylabel("flexion (°)", fontsize=8)
    ax2.set_ylabel("assistance (N·m)", fontsize=8)
    ax2.set_xlabel("time (s)", fontsize=8)
    for ax in (ax1, ax2):
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)


def figure_pdf(fig: Figure) -> bytes:
    """The figure as PDF bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="pdf")
    return buf.getvalue()


def session_pdf(
    info: SessionInfo,
    notes: SessionNotes,
    events: Sequence[dict[str, Any]],
    samples: dict[str, np.ndarray],
    metrics: SessionMetrics,
    subject: Mapping[str, Any] | None = None,
) -> bytes:
    """The session report as PDF bytes (:func:`session_figure`, rendered): for a worker process."""
    return figure_pdf(session_figure(info, notes, events, samples, metrics, subject))
