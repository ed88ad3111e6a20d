"""The viser 3D view: a seated leg following the live state, with live plots.

:class:`LegViewer` starts a :class:`viser.ViserServer` on loopback (the app relays it
under ``/viser/``), builds the leg (:mod:`server.viewer.scene`) and the panels
(:mod:`server.viewer.plots`), and runs one thread that reads the live state (the
runner's snapshot, through the callable it is given) at ``scene_rate_hz`` and moves the
knee and target frames. It never runs inside the control loop and has no control in
it: the view cannot start or change a session.

viser moves silently to the next free port when the requested one is taken; the viewer
compares :meth:`viser.ViserServer.get_port` with the request, logs a warning and
reports it in :attr:`LegViewer.info` (shown in ``/api/status``).

viser's own port answers nothing without the key of :attr:`LegViewer.gate`, which only
the app's relay adds (:mod:`server.viewer.gate`).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import viser

from server.viewer.gate import ViewerGate, ViewerGateError
from server.viewer.plots import LivePlots
from server.viewer.scene import LegDimensions, LegHandles, build_leg, knee_angle_rad, knee_wxyz

log = logging.getLogger("orthosis.viewer")

LiveState = Mapping[str, Any]

CAMERA_POSITION_M = (1.0, -1.15, 0.72)
"""Where the view looks from: in front of the knee, to the side, above the seat."""
CAMERA_LOOK_AT_M = (0.3, 0.0, 0.28)
"""The point it looks at: between the thigh and the foot, so the whole leg is in view."""


class LegViewer:
    """The viser server, its scene and the thread that animates it.

    Args:
        live_state: Returns the current live state (``state``, ``session_id``,
            ``q_rad``, ``q_des_rad``, ... as in ``/api/status``); called from the
            viewer thread.
        port: viser's loopback port (0: any free port).
        rest_angle_rad: Knee angle shown before any session ran.
        scene_rate_hz: Scene updates per second (30-60).
        plot_every: Push the plots every this many scene updates.

    Concurrency: :meth:`start` and :meth:`stop` from the owner's thread; the
    inspection methods from any thread.
    """

    def __init__(
        self,
        live_state: Callable[[], LiveState],
        *,
        port: int,
        rest_angle_rad: float = -1.54,
        scene_rate_hz: float = 30.0,
        plot_every: int = 3,
    ) -> None:
        self._live_state = live_state
        self.requested_port = port
        self.rest_angle_rad = rest_angle_rad
        self.period_s = 1.0 / scene_rate_hz
        self.plot_every = plot_every
        self.server: viser.ViserServer | None = None
        self.port: int | None = None
        self.handles: LegHandles | None = None
        self.plots: LivePlots | None = None
        self.last_knee_angle_rad = rest_angle_rad
        self.last_target_angle_rad: float | None = None
        self.updates = 0
        self.gate = ViewerGate()
        """Only requests with this gate's key reach viser's port (the relay adds it)."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ----- lifecycle -----------------------------------------------------------------

    def start(self) -> None:
        """Start viser, gate its port, build the scene and the panels, start the update thread.

        Raises:
            ViewerGateError: viser's port could not be gated (viser is stopped again).
        """
        # viser prints a boxed panel with its own port's URL, whatever ``verbose`` says; beside
        # the server's one line it read as the address to open. Its port is internal.
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host="127.0.0.1", port=self.requested_port, label="Knee orthosis", verbose=False)
        self.server = server
        self.port = server.get_port()
        try:
            self.gate.install(server, self.port)
        except ViewerGateError:
            self.server = None
            server.stop()
            raise
        if self.requested_port and self.port != self.requested_port:
            log.warning(
                "viser port %d is taken; the 3D view runs on port %d instead (relayed at /viser/ all the same)",
                self.requested_port,
                self.port,
            )
        server.scene.set_up_direction("+z")
        server.initial_camera.position = CAMERA_POSITION_M
        server.initial_camera.look_at = CAMERA_LOOK_AT_M
        self.handles = build_leg(server.scene, LegDimensions(), self.rest_angle_rad)
        self.plots = LivePlots(server.gui)
        # The scene first: the panel (plots, status) starts folded; the dashboard shows the state.
        server.gui.configure_theme(show_logo=False, show_share_button=False)
        server.gui.main_panel.minimize()
        self._thread = threading.Thread(target=self._run, name="viser-scene", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and the viser server (safe to call twice)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    # ----- inspection ----------------------------------------------------------------

    @property
    def info(self) -> dict[str, Any]:
        """Where viser runs, and a warning when it is not the configured port."""
        moved = bool(self.requested_port) and self.port is not None and self.port != self.requested_port
        return {
            "enabled": True,
            "requested_port": self.requested_port,
            "port": self.port,
            "port_moved": moved,
            "warning": f"viser port {self.requested_port} was taken; using {self.port}" if moved else None,
            "clients": self.client_count(),
        }

    def client_count(self) -> int:
        """viser clients connected now."""
        server = self.server
        return 0 if server is None else len(server.get_clients())

    def shown_knee_angle_rad(self) -> float | None:
        """The knee angle the scene shows now, read back from the viser node's ``wxyz``."""
        if self.server is None:
            return None
        node = self.server.scene.get_handle_by_name("/leg/knee")
        return None if node is None else knee_angle_rad(tuple(node.wxyz))

    # ----- the update thread -----------------------------------------------------------

    def _run(self) -> None:
        next_s = time.monotonic()
        session_id: object = None
        last_error_s = -math.inf
        frame = 0
        while not self._stop.is_set():
            next_s += self.period_s
            try:
                live = self._live_state()
                if live.get("session_id") != session_id:
                    session_id = live.get("session_id")
                    if self.plots is not None:
                        self.plots.clear()
                self._update(live, frame)
            except Exception:  # the view must keep running whatever one frame did
                now = time.monotonic()
                if now - last_error_s > 10.0:
                    log.exception("viewer update failed")
                    last_error_s = now
            frame += 1
            delay = next_s - time.monotonic()
            if delay < -self.period_s:  # fell behind: do not burst
                next_s = time.monotonic()
            self._stop.wait(max(0.0, delay))

    def _update(self, live: LiveState, frame: int) -> None:
        handles, plots = self.handles, self.plots
        assert handles is not None and plots is not None
        active = live.get("state") in ("running", "stopping")
        q = live.get("q_rad")
        if not isinstance(q, (int, float)) or not math.isfinite(q):
            q = self.rest_angle_rad if live.get("session_id") is None else self.last_knee_angle_rad
        if abs(q - self.last_knee_angle_rad) > 1e-6 or self.updates == 0:
            handles.knee.wxyz = knee_wxyz(q)
            self.last_knee_angle_rad = q
        q_des = live.get("q_des_rad")
        if active and isinstance(q_des, (int, float)) and math.isfinite(q_des):
            if q_des != self.last_target_angle_rad:
                handles.target.wxyz = knee_wxyz(q_des)
                self.last_target_angle_rad = q_des
            if not handles.target.visible:
                handles.target.visible = True
        elif handles.target.visible:
            handles.target.visible = False
        if active:
            plots.append(live)
        if frame % self.plot_every == 0:
            plots.push()
        if frame % 15 == 0:
            plots.set_status(live)
        self.updates += 1
