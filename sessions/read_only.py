"""The history of a database this process does not own: reads only.

A server started with ``--read-only`` (while another server owns the database, or to
browse a copy) opens the file with read-only connections only: no migrations, no
recorder, and sessions found ``running`` are left alone (their owner may be recording
them). It has no writes (see :mod:`sessions.store_roles`).
"""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType
from typing import Self

from control_core.actuators.profile import DeviceProfile
from sessions.reader import SessionReader
from sessions.store_roles import StoreRoles


class ReadOnlyStore:
    """The read side of :class:`~sessions.store.SessionStore` (it fills no writing role).

    Args:
        path: An existing database at the current schema version.

    Raises:
        NotFoundError: The file does not exist.
        SchemaError: The file is older or newer than this software.
    """

    read_only = True

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path).expanduser()
        self._reader = SessionReader(self.path)

    @property
    def queries(self) -> SessionReader:
        """The shared reader."""
        return self._reader

    def reader(self) -> SessionReader:
        """A new private read-only connection (the caller closes it)."""
        return SessionReader(self.path)

    def device_profile(self) -> DeviceProfile:
        """The owner's device profile, as stored."""
        return self._reader.device_profile()

    def roles(self) -> StoreRoles:
        """The history only: every write is refused."""
        return StoreRoles.history_only(self)

    def close(self) -> None:
        """Close the reader."""
        self._reader.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
