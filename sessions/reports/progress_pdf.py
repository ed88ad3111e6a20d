"""The progress report over a date range: a patient's measures per session, plotted over dates.

Drawn with matplotlib's object API and written by its PDF backend, from the same data
as ``GET /api/subjects/{id}/progress`` (:func:`sessions.progress.progress_answer`).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from datetime import datetime, timedelta
from typing import TYPE_CHECKING, Any

from sessions.reports.literal_text import literal_text
from sessions.reports.session_pdf import A4_IN, figure_pdf
from sessions.wording import ENDINGS_SHORT, EXERCISES, SIDES

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PANELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Range of motion reached (°)", ("rom_deg",)),
    ("Tracking error, RMSE (°)", ("rmse_deg",)),
    ("Assistance torque (N·m)", ("peak_torque_nm", "mean_torque_nm")),
)
"""The clinical panels, one row each (the controller's gains are an engineer's: not printed)."""
TABLE_ROWS = 14


@literal_text
def progress_figure(answer: dict[str, Any], *, since: str | None = None, until: str | None = None) -> Figure:
    """The report's page: header, the panels, the extra measures side by side (each in its unit), the table."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4_IN)
    subject = answer["subject"]
    points = answer["points"]
    labels = {s["key"]: s["label"] for s in answer["series"]}
    fig.text(0.06, 0.965, "Knee orthosis — progress report", fontsize=15, weight="bold", va="top")
    first = points[0]["started_at"][:10] if points else "—"
    last = points[-1]["started_at"][:10] if points else "—"
    span = f"{since or first} to {until or last}"
    head = [
        f"Patient: {subject['code']}     Affected: {SIDES.get(subject.get('affected_side', ''), '—')}",
        f"Diagnosis: {subject.get('diagnosis') or '—'}",
        f"Sessions from {span}: {len(points)}",
    ]
    for i, line in enumerate(head):
        fig.text(0.06, 0.935 - 0.019 * i, line, fontsize=10, va="top")
    dates = [datetime.fromisoformat(p["started_at"]) for p in points]
    extra = [s for s in answer.get("extra_series", []) if s.get("points")]
    rows = len(PANELS) + (1 if extra else 0)
    top, bottom, gap = 0.86, 0.36, 0.035
    height = (top - bottom) / rows - gap

    def axes(row: int, title: str, column: int = 0, columns: int = 1) -> Axes:
        from matplotlib.dates import AutoDateLocator, DateFormatter

        width = (0.84 - 0.06 * (columns - 1)) / columns
        title_room = 0.0 if columns == 1 else 0.015  # a title of two lines
        y = top - (row + 1) * (height + gap) + gap
        ax = fig.add_axes((0.1 + column * (width + 0.06), y, width, height - title_room))
        ax.set_title(title, fontsize=8.5 if columns == 1 else 7.5, loc="left")
        ax.tick_params(labelsize=7 if columns == 1 else 6)
        ax.xaxis.set_major_locator(AutoDateLocator(minticks=2, maxticks=8 if columns == 1 else 3))  # type: ignore[no-untyped-call]
        ax.xaxis.set_major_formatter(DateFormatter("%d %b"))  # type: ignore[no-untyped-call]
        ax.grid(alpha=0.3)
        return ax

    for i, (title, keys) in enumerate(PANELS):
        ax = axes(i, title)
        for key in keys:
            _series(ax, dates, [p.get(key) for p in points], labels.get(key, key))
        if len(keys) > 1 and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6.5, loc="best")
    for j, s in enumerate(extra):
        when = [datetime.fromisoformat(p["started_at"]) for p in s["points"]]
        title = f"{s['label']} ({s['unit']})" if s["unit"] else s["label"]
        ax = axes(len(PANELS), textwrap.fill(title, 24), j, len(extra))
        _series(ax, when, [p["value"] for p in s["points"]], s["label"])
    _table(fig, points, y=0.32)
    fig.text(0.06, 0.045, "Signature: ______________________________     Date: ______________", fontsize=10)
    return fig


def _series(ax: Axes, dates: Sequence[datetime], values: Sequence[float | None], label: str) -> None:
    """Plot one measure over dates; points less than a day apart get a day either side (a scale of days)."""
    pairs = [(d, v) for d, v in zip(dates, values, strict=True) if v is not None]
    if pairs:
        when: list[Any] = [d for d, _ in pairs]
        ax.plot(when, [v for _, v in pairs], "o-", ms=3, lw=1, label=label)
        if max(when) - min(when) < timedelta(days=1):
            ax.set_xlim(min(when) - timedelta(days=1), max(when) + timedelta(days=1))


def _table(fig: Figure, points: Sequence[dict[str, Any]], *, y: float) -> None:
    fig.text(0.06, y, "Sessions", fontsize=10, weight="bold", va="top")
    y -= 0.02
    fig.text(
        0.06,
        y,
        "Date              Protocol / exercise        Outcome                 ROM     Effort  Pain",
        fontsize=7.5,
        family="DejaVu Sans Mono",
        va="top",
    )
    shown = list(points[-TABLE_ROWS:])
    for p in shown:
        y -= 0.0145
        rom = "—" if p.get("rom_deg") is None else f"{p['rom_deg']:.0f}°"
        what = textwrap.shorten(
            p.get("protocol") or EXERCISES.get(p.get("trajectory_kind") or "", "—"), 26, placeholder="…"
        )
        outcome = textwrap.shorten(ENDINGS_SHORT.get(p["status"], p["status"]), 23, placeholder="…")
        borg = "—" if p.get("borg_cr10") is None else f"{p['borg_cr10']:g}"
        pain = "—" if p.get("pain_nrs") is None else str(p["pain_nrs"])
        line = f"{p['started_at'][:16].replace('T', ' '):17} {what:26} {outcome:23} {rom:>5}   {borg:>5}  {pain:>4}"
        fig.text(0.06, y, line, fontsize=7.5, family="DejaVu Sans Mono", va="top")
    if len(points) > len(shown):
        fig.text(0.06, y - 0.0145, f"(the {len(shown)} latest of {len(points)} sessions)", fontsize=7.5, va="top")


def progress_pdf(answer: dict[str, Any], since: str | None = None, until: str | None = None) -> bytes:
    """The progress report as PDF bytes (:func:`progress_figure`, rendered): for a worker process."""
    return figure_pdf(progress_figure(answer, since=since, until=until))
