"""The orthosis server: FastAPI app, control service, recorder and the viser 3D view.

``create_app(settings)`` builds the app (:mod:`server.app`); ``orthosis serve`` runs it
under uvicorn (:mod:`server.cli`).
"""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("knee-orthosis")
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"
