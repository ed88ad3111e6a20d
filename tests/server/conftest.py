"""The server tests' shared fixtures: one real app per test module, and a client of it.

A module says how its server differs from the default (no 3D view, no token) by
defining ``server_settings``; ``srv`` and ``client`` are then the same everywhere.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from server.settings import Settings
from testbed.servers import ServerThread

CLIENT_TIMEOUT_S = 60.0
"""Longest wait of the shared client for one answer (an upper bound: a slow answer fails its own test)."""


@pytest.fixture(scope="module")
def server_settings() -> dict[str, Any]:
    """The module's server settings besides its database; a module overrides this fixture."""
    return {"viewer": False}


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory, server_settings: dict[str, Any]) -> Iterator[ServerThread]:
    """The real app under uvicorn on a loopback port, with a database of its own, for the module."""
    db = tmp_path_factory.mktemp("server") / "orthosis.sqlite3"
    with ServerThread(Settings(db_path=db, **server_settings)) as server:
        yield server


@pytest.fixture(scope="module")
def client(srv: ServerThread) -> Iterator[httpx.Client]:
    """An HTTP client of ``srv``, with its token when it has one."""
    token = srv.settings.token
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=srv.url, timeout=CLIENT_TIMEOUT_S, headers=headers) as c:
        yield c
