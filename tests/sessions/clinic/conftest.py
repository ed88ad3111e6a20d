"""Two devices sharing one clinic database (a real PostgreSQL the tests started)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from sessions import SessionStore
from sessions.clinic.uploader import ClinicUploader
from tests.support.clinic import Device


@pytest.fixture
def devices(tmp_path: Path, clinic_url: str) -> Iterator[tuple[Device, Device]]:
    """Devices ``a`` and ``b``: their own SQLite files, uploaders on the same clinic database."""
    stores = [SessionStore(tmp_path / name / "orthosis.sqlite3") for name in ("a", "b")]
    yield tuple(Device(s, ClinicUploader(s, clinic_url)) for s in stores)  # type: ignore[misc]
    for store in stores:
        store.close()
