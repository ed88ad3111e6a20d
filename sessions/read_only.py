"""The history of a database this process does not own: reads only.

A server started with ``--read-only`` (while another server owns the database, or to
browse a copy) opens the file with read-only connections only: no migrations, no
recorder, and sessions found ``running`` are left alone (their owner may be recording
them). Every write answers :class:`ReadOnlyStoreError`.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from control_core.actuators.profile import DeviceProfile
from sessions.errors import StoreError
from sessions.reader import SessionReader


class ReadOnlyStoreError(StoreError):
    """A write was asked of a store opened read-only."""

    def __init__(self) -> None:
        super().__init__("this server shows the history read-only; changes are made on the server that owns it")


class ReadOnlyStore:
    """The read side of :class:`~sessions.store.SessionStore`; its writes refuse.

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

    def mark_unfinished_aborted(self, reason: str = "") -> list[int]:
        """Nothing: running sessions belong to the owner."""
        return []

    def create_subject(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def update_subject(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def delete_subject(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def create_session(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def delete_session(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def device_profile(self) -> DeviceProfile:
        """The owner's device profile, as stored."""
        return self._reader.device_profile()

    def save_device_profile(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def update_config(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def start_identification(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def finish_identification(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def accept_identification(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def fail_unfinished_identifications(self, *args: Any, **kwargs: Any) -> int:
        """Nothing: unfinished identifications belong to the owner."""
        return 0

    def create_protocol(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def update_protocol(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def delete_protocol(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def save_notes(self, *args: Any, **kwargs: Any) -> Any:
        raise ReadOnlyStoreError

    def close(self) -> None:
        """Close the reader."""
        self._reader.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
