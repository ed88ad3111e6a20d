"""Live uPlot panels and the status line of the 3D view, in a clinician's words and units.

The panels show a rolling window (``window_s``, 10 s by default) of the states the
viewer thread samples from the runner's snapshot (30 Hz): the knee's flexion against
its target and the tracking error (degrees), the assistance torque (N·m), and, folded
under "Engineering", the three gains. Each :meth:`LivePlots.push` sends whole arrays
(a few hundred points), so it runs at a lower rate than the scene update.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from control_core.angles import flexion_deg_series
from sessions.wording import ENDINGS, LIVE_STATES

_FIELDS = ("t_s", "q_des_rad", "q_rad", "error_rad", "tau_nm", "kp", "ki", "kd")


def _num(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else math.nan


def _series(label: str, stroke: str, scale: str = "y", dash: tuple[float, ...] | None = None) -> uplot.Series:
    series: uplot.Series = {"label": label, "stroke": stroke, "width": 2, "scale": scale}
    if dash:
        series["dash"] = dash
    return series


def status_markdown(live: Mapping[str, Any]) -> str:
    """The status line in words: the session's state, its time and its tracking error in degrees.

    The loop's health (rate, lateness) is an engineer's: it is on the dashboard, under
    "Engineering", not here.
    """
    state = str(live.get("state", "idle"))
    sid = live.get("session_id")
    words = LIVE_STATES.get(state, state)
    parts = [f"**{words[:1].upper()}{words[1:]}**" + (f" · session {sid}" if sid is not None else "")]
    t = live.get("t_s")
    if isinstance(t, (int, float)) and state in ("running", "stopping"):
        parts.append(f"{t:.0f} s")
    rmse = live.get("rmse_rad")
    if isinstance(rmse, (int, float)) and math.isfinite(rmse):
        parts.append(f"tracking error (RMSE) {math.degrees(rmse):.1f}°")
    line = " · ".join(parts)
    ending = live.get("ending")
    if state not in ("running", "stopping") and isinstance(ending, str) and ending in ENDINGS:
        line += f"  \nlast session: {ENDINGS[ending]}"
    return line + "  \n_view only: sessions are run from the dashboard_"


class LivePlots:
    """Rolling-window uPlot panels plus a markdown status line.

    Args:
        gui: The server's GUI API.
        window_s: Width of the rolling window.
        max_points: Points kept (the sampling rate times the window, with margin).

    Concurrency: used by the viewer thread only.
    """

    def __init__(self, gui: viser.GuiApi, *, window_s: float = 10.0, max_points: int = 600) -> None:
        self.window_s = window_s
        self._rows: deque[tuple[float, ...]] = deque(maxlen=max_points)
        self._dirty = False
        self.status = gui.add_markdown("**Idle**")
        empty = self._columns()
        axes_y: tuple[uplot.Axis, ...] = ({}, {"size": 60})
        self.angle = gui.add_uplot(
            (empty[0], empty[1], empty[2]),
            (
                {"label": "t (s)"},
                _series("target (° flexion)", "#2ca02c", dash=(6, 4)),
                _series("knee (° flexion)", "#1f77b4"),
            ),
            title="Knee flexion",
            scales={"x": {"time": False}},
            axes=axes_y,
            aspect=2.0,
        )
        self.error = gui.add_uplot(
            (empty[0], empty[3]),
            ({"label": "t (s)"}, _series("error (°)", "#d62728")),
            title="Tracking error",
            scales={"x": {"time": False}},
            axes=axes_y,
            aspect=2.5,
        )
        self.torque = gui.add_uplot(
            (empty[0], empty[4]),
            ({"label": "t (s)"}, _series("assistance (N·m)", "#9467bd")),
            title="Assistance torque",
            scales={"x": {"time": False}},
            axes=axes_y,
            aspect=2.5,
        )
        with gui.add_folder("Engineering: the controller's gains", expand_by_default=False):
            self.gains = gui.add_uplot(
                (empty[0], empty[5], empty[6], empty[7]),
                (
                    {"label": "t (s)"},
                    _series("Kp", "#ff7f0e", "kp"),
                    _series("Ki", "#17becf", "kikd"),
                    _series("Kd", "#8c564b", "kikd"),
                ),
                title="Gains (Kp left, Ki and Kd right)",
                scales={"x": {"time": False}, "kp": {"auto": True}, "kikd": {"auto": True}},
                axes=(
                    {},
                    {"scale": "kp", "size": 60},
                    {"scale": "kikd", "side": 1, "size": 50, "grid": {"show": False}},
                ),
                aspect=2.0,
            )
        self._status_text = ""

    def _columns(self) -> list[np.ndarray]:
        """The window's columns, angles as shown: flexion and error in degrees (flexion = −q)."""
        if not self._rows:
            return [np.zeros(0, dtype=np.float64) for _ in _FIELDS]
        block = np.asarray(self._rows, dtype=np.float64)
        columns = [np.ascontiguousarray(block[:, i]) for i in range(len(_FIELDS))]
        columns[1] = flexion_deg_series(columns[1])
        columns[2] = flexion_deg_series(columns[2])
        columns[3] = np.degrees(columns[3])
        return columns

    def clear(self) -> None:
        """Forget the window (a new session starts)."""
        self._rows.clear()
        self._dirty = True

    def append(self, live: Mapping[str, Any]) -> None:
        """Add the state at one instant (ignored when its time did not advance)."""
        t = _num(live.get("t_s"))
        if math.isnan(t) or (self._rows and t <= self._rows[-1][0]):
            return
        self._rows.append(tuple(_num(live.get(name)) for name in _FIELDS))
        while self._rows and self._rows[0][0] < t - self.window_s:
            self._rows.popleft()
        self._dirty = True

    def push(self) -> None:
        """Send the window to the clients when it changed."""
        if not self._dirty:
            return
        self._dirty = False
        c = self._columns()
        self.angle.data = (c[0], c[1], c[2])
        self.error.data = (c[0], c[3])
        self.torque.data = (c[0], c[4])
        self.gains.data = (c[0], c[5], c[6], c[7])

    def set_status(self, live: Mapping[str, Any]) -> None:
        """Update the status line when its text changed."""
        text = status_markdown(live)
        if text != self._status_text:
            self._status_text = text
            self.status.content = text
