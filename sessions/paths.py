"""Where the session database lives when nobody says otherwise."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

DB_ENV_VAR = "ORTHOSIS_DB"
"""Environment variable holding the database path."""

DB_FILE_NAME = "orthosis.sqlite3"


def default_db_path(env: Mapping[str, str] | None = None) -> Path:
    """The database path to use when the caller gives none.

    Order: ``$ORTHOSIS_DB`` if set and non-empty; else ``$XDG_DATA_HOME/orthosis/``;
    else ``~/.local/share/orthosis/orthosis.sqlite3``. Nothing is created here.

    Args:
        env: Environment to read (``os.environ`` when None), for tests.

    Returns:
        The path (``~`` expanded, not resolved).
    """
    env = os.environ if env is None else env
    explicit = env.get(DB_ENV_VAR, "").strip()
    if explicit:
        return Path(explicit).expanduser()
    data_home = env.get("XDG_DATA_HOME", "").strip()
    base = Path(data_home).expanduser() if data_home else Path.home() / ".local" / "share"
    return base / "orthosis" / DB_FILE_NAME
