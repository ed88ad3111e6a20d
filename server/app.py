"""The app factory: ``create_app(settings)``.

One process holds everything, started and stopped by the app's lifespan (no module-level
state: two apps in one process are independent):

1. the :class:`~sessions.store.SessionStore` (sessions found ``running`` from a
   previous process are marked ``aborted``);
2. the :class:`~sessions.control.service.ControlService` (runner and recorder per session);
3. the :class:`~server.telemetry.TelemetryHub` task (50 Hz WebSocket fan-out);
4. the :class:`~server.viewer.LegViewer` (viser on loopback, relayed at ``/viser/``).

On shutdown (Ctrl+C, SIGTERM through uvicorn) the order is reversed: telemetry ends,
a running session is stopped through the safe stop and closed as ``stopped`` by its
recorder, viser stops, the database is closed.

Every request first passes the Host/Origin rules, the body limits and the strict JSON
check (:func:`server.http.hardening.harden`); the e-stop is also served on a port of its own
by a process of its own (:mod:`server.estop.process`, started by the lifespan), which
presses the :class:`~control_core.runtime.commands.EstopLine` every session's loop reads.

Routes: ``/api/health`` and ``/api/login`` are open; every other API route, the
WebSockets and the viser relay need the token when one is set (router dependencies).
The static page (``web/``) is mounted at ``/`` and open (it holds no data and must load
to ask for the token); ``/vendor/plotly.min.js`` is served from the installed
``plotly`` package. ``/docs`` and ``/openapi.json`` need the token.
"""

from __future__ import annotations

import asyncio
import importlib.util
import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from functools import partial
from pathlib import Path
from typing import Any

import httpx
from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, Response
from starlette.requests import Request

from control_core.runtime.commands import EstopLine
from control_core.subject import SUBJECT_PRESETS, TYPICAL_ADULT
from server import __version__
from server.errors import OPEN, PROTECTED, install_error_handlers
from server.http.auth import require_token
from server.http.hardening import harden, policy_of, start_estop_listener
from server.http.static import PrecompressedFile, page_files
from server.jobs.hardware import HardwareService, adopt_profile_options
from server.jobs.identification import IdentificationService
from server.jobs.pdfs import PdfJobs
from server.jobs.sweeps import SweepService, sweeps_root
from server.passive_dynamics import progress_series
from server.routes import (
    access,
    clinic,
    control,
    device,
    pendulum,
    progress,
    protocols,
    session_records,
    sessions,
    subjects,
    sweeps,
    telemetry,
    tracking_identification,
    viser_relay,
)
from server.settings import Settings
from server.supervision import EstopWatch, RecorderWatch
from server.telemetry import TelemetryHub
from server.viewer import LegViewer
from server.viewer.view_port import ViewPortServer
from sessions.clinic.connection import describe
from sessions.control.service import ControlService
from sessions.errors import NotFoundError
from sessions.owner import DatabaseOwner
from sessions.read_only import ReadOnlyStore
from sessions.store import SessionStore
from sessions.store_roles import StoreRoles

log = logging.getLogger("orthosis.server")


def _plotly_js() -> Path | None:
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "package_data" / "plotly.min.js"
    return path if path.is_file() else None


def _seed_demo_subjects(store: SessionStore) -> None:
    """Create the paper's subjects A and B (codes ``A``, ``B``) when missing."""
    for preset in SUBJECT_PRESETS.values():
        try:
            store.queries.get_subject_by_code(preset.code)
        except NotFoundError:
            overrides = {
                k: v
                for k, v in preset.to_dict().items()
                if k not in ("code", "body_mass_kg", "height_m") and v != getattr(TYPICAL_ADULT, k)
            }
            store.create_subject(
                preset.code,
                body_mass_kg=preset.body_mass_kg,
                height_m=preset.height_m,
                plant_overrides=overrides,
                notes="paper subject (demo)",
            )


def _open_station(url: str) -> StoreRoles:
    from sessions.clinic.station import StationStore

    return StationStore(url).roles()


def _start_uploader(store: SessionStore, url: str) -> Any:
    """The clinic uploader in a thread of this process (the control loop has its own process)."""
    from sessions.clinic.uploader import ClinicUploader

    uploader = ClinicUploader(store, url)
    uploader.start()
    return uploader


async def _open_store(settings: Settings) -> tuple[StoreRoles, DatabaseOwner | None, Any]:
    """The server's store by role (station, read-only view or owned database), its owner lock, the clinic uploader."""
    if settings.store_url is not None:
        station = await asyncio.to_thread(_open_station, settings.store_url)
        log.info("clinic station: every device's history from %s; no control loop", describe(settings.store_url))
        return station, None, None
    if settings.read_only:
        history = await asyncio.to_thread(ReadOnlyStore, settings.db_path)
        log.warning("read-only history mode: %s is shown, nothing is recorded or changed", settings.db_path)
        return history.roles(), None, None
    # Only a dead owner's sessions may be marked aborted: take the database first.
    owner = DatabaseOwner(settings.db_path, port=settings.port)
    await asyncio.to_thread(owner.acquire)
    owned = await asyncio.to_thread(SessionStore, settings.db_path)
    aborted = await asyncio.to_thread(owned.mark_unfinished_aborted)
    if aborted:
        log.warning("sessions left running by a previous process marked aborted: %s", aborted)
    if settings.demo_subjects:
        await asyncio.to_thread(_seed_demo_subjects, owned)
    uploader = _start_uploader(owned, settings.clinic_url) if settings.clinic_url is not None else None
    return StoreRoles.of_owner(owned), owner, uploader


async def _build_service(settings: Settings, roles: StoreRoles, estop_line: EstopLine) -> ControlService:
    """The control service over the store, with the device profile's bus options."""
    can_options = await asyncio.to_thread(adopt_profile_options, roles.device_profile, settings.bus_options())
    return ControlService(
        roles,
        settings.backend,
        loop_in_process=settings.loop_in_process,
        can_options=can_options,
        can_trace_dir=settings.can_trace_dir,
        estop_line=estop_line,
    )


async def _start_viewer(app: FastAPI, settings: Settings, service: ControlService) -> None:
    """The 3D view and its view port, when the settings ask for them (``app.state.viewer``, ``view_port``)."""
    viewer: LegViewer | None = None
    view_port: ViewPortServer | None = None
    if settings.viewer:
        viewer = LegViewer(lambda: {**service.live_state(), "timing": service.timing}, port=settings.viser_port)
        await asyncio.to_thread(viewer.start)
        view_port = ViewPortServer(app, settings, policy_of(settings))
        view_port.share(viewer=viewer, viser_http=app.state.viser_http)
        await view_port.start()
    app.state.viewer = viewer
    app.state.view_port = view_port


async def _stop_viewer(app: FastAPI) -> None:
    if app.state.view_port is not None:
        await app.state.view_port.stop()
    if app.state.viewer is not None:
        await asyncio.to_thread(app.state.viewer.stop)


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.settings
    previous_switch_interval_s = sys.getswitchinterval()
    switch_interval_s = settings.effective_switch_interval_s()
    if switch_interval_s is not None:
        # A loop thread in this process must get the GIL back quickly.
        sys.setswitchinterval(switch_interval_s)
    roles, owner, uploader = await _open_store(settings)
    store = roles.history
    estop_line = EstopLine()  # pressed by the e-stop listener's process, read by every loop
    service = await _build_service(settings, roles, estop_line)
    hub = TelemetryHub(service)
    watch = RecorderWatch(service)
    app.state.hardware = HardwareService(service)
    app.state.identification = await asyncio.to_thread(IdentificationService, roles)
    app.state.pdfs = PdfJobs()  # reports in worker processes of their own (server/jobs/pdfs.py)
    app.state.sweeps = SweepService(sweeps_root(settings.db_path))  # workers of their own; see server/jobs/sweeps.py
    app.state.progress_sources.append(partial(progress_series, store))  # the pendulum test's measures
    app.state.store = store
    app.state.roles = roles
    app.state.uploader = uploader
    app.state.service = service
    app.state.hub = hub
    app.state.viser_http = httpx.AsyncClient(timeout=10.0, headers={"Accept-Encoding": "identity"})
    await _start_viewer(app, settings, service)
    hub.start()
    watch.start()
    listener = await start_estop_listener(app, estop_line)
    estop_watch = EstopWatch(listener)
    estop_watch.start()
    log.info("orthosis server ready (db %s, backend %s)", settings.db_path, settings.backend)
    try:
        yield
    finally:
        log.info("shutting down")
        await estop_watch.stop()
        await asyncio.to_thread(listener.stop)
        await watch.stop()
        await hub.stop()
        await asyncio.to_thread(service.shutdown, settings.shutdown_timeout_s)
        app.state.identification.shutdown()
        await asyncio.to_thread(app.state.pdfs.shutdown)
        await asyncio.to_thread(app.state.sweeps.shutdown)
        if uploader is not None:
            await asyncio.to_thread(uploader.stop)
        await _stop_viewer(app)
        await app.state.viser_http.aclose()
        await asyncio.to_thread(store.close)
        if owner is not None:
            owner.release()
        sys.setswitchinterval(previous_switch_interval_s)
        log.info("shut down cleanly")


def create_app(settings: Settings) -> FastAPI:
    """Build the app for ``settings`` (checked first).

    Raises:
        SettingsError: Unsafe or inconsistent settings (e.g. a public host without token).
    """
    settings.check()
    app = FastAPI(
        title="Knee orthosis",
        version=__version__,
        description="Control and history API of the powered knee orthosis (see docs/api.md).",
        lifespan=_lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,
    )
    app.state.settings = settings
    app.state.viewer = None
    app.state.view_port = None
    app.state.progress_sources = []  # sessions.progress.ExtraSeriesSource: measures added to a patient's progress
    install_error_handlers(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_credentials=True,
            allow_methods=["GET", "POST", "PATCH", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    protected = [Depends(require_token)]
    app.include_router(access.router, responses=OPEN)
    for module in (
        control,
        subjects,
        progress,
        protocols,
        sessions,
        session_records,
        pendulum,
        tracking_identification,
        device,
        clinic,
        sweeps,
        telemetry,
        viser_relay,
    ):
        app.include_router(module.router, dependencies=protected, responses=PROTECTED)

    @app.get("/openapi.json", include_in_schema=False, dependencies=protected)
    async def openapi() -> JSONResponse:
        return JSONResponse(app.openapi())

    @app.get("/docs", include_in_schema=False, dependencies=protected)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url="/openapi.json", title="Knee orthosis API")

    plotly_path = _plotly_js()
    plotly = PrecompressedFile(plotly_path, "application/javascript") if plotly_path is not None else None

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    async def plotly_js(request: Request) -> Response:
        if plotly is None:
            return Response("plotly is not installed", status_code=404, media_type="text/plain")
        return await plotly.response(request)

    harden(app, settings)
    web = settings.resolved_web_dir()
    if web.is_dir():
        app.mount("/", page_files(web), name="web")
    else:
        log.warning("no web page folder at %s; only the API is served", web)
    return app


def app_state(app: FastAPI) -> dict[str, Any]:
    """The objects the lifespan created (for tests and benchmarks in the same process)."""
    names = ("store", "service", "hub", "viewer", "settings", "uploader")
    return {name: getattr(app.state, name, None) for name in names}
