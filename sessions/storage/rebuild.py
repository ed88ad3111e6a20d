"""Changing a table's constraints: SQLite cannot alter a CHECK in place, so the table is rebuilt.

SQLite's documented procedure, inside the migration's transaction with foreign keys off
(the migration is marked ``rebuilds_tables``): a new table from the old one's own SQL
with the change, every row copied, the old table dropped, the new one renamed, its
indexes and triggers made again, then ``foreign_key_check``. Rows that refer to the
table keep referring to it by name, so nothing that points at it is lost.
"""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Callable

from sessions.errors import SchemaError

STATUSES_V3 = "'running', 'completed', 'stopped', 'estopped', 'faulted', 'aborted'"
"""The session statuses the sessions table took from migration 3 to 9."""

STATUSES_V10 = "'starting', 'running', 'completed', 'stopped', 'estopped', 'faulted', 'aborted', 'refused'"
"""The session statuses from migration 10 (a row written ``starting``, a refused start kept).

Frozen, as every migration is; ``tests/sessions/test_store.py`` checks that the
newest list is :func:`sessions.status.status_check_sql`."""


def rebuild_table(conn: sqlite3.Connection, table: str, change: Callable[[str], str]) -> None:
    """Rebuild ``table`` from its own ``CREATE TABLE`` text passed through ``change``.

    Raises:
        SchemaError: The table is missing, ``change`` changed nothing, or the rebuild
            would break a foreign key reference.
    """
    row = conn.execute("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?", (table,)).fetchone()
    if row is None:
        raise SchemaError(f"no table {table!r} to rebuild")
    old_sql = str(row[0])
    new_sql = change(old_sql)
    if new_sql == old_sql:
        raise SchemaError(f"rebuilding {table!r} would change nothing")
    header = re.compile(rf'^CREATE TABLE\s+("?){re.escape(table)}\1\s*\(')
    if not header.match(new_sql):
        raise SchemaError(f"unexpected definition of {table!r}")
    rebuilt = f"{table}_rebuilt"
    others = conn.execute(
        "SELECT sql FROM sqlite_master WHERE tbl_name = ? AND type IN ('index', 'trigger') AND sql IS NOT NULL",
        (table,),
    ).fetchall()
    columns = ", ".join(f'"{r[1]}"' for r in conn.execute(f'PRAGMA table_info("{table}")'))
    conn.execute(header.sub(f'CREATE TABLE "{rebuilt}" (', new_sql, count=1))
    conn.execute(f'INSERT INTO "{rebuilt}" ({columns}) SELECT {columns} FROM "{table}"')
    conn.execute(f'DROP TABLE "{table}"')
    conn.execute(f'ALTER TABLE "{rebuilt}" RENAME TO "{table}"')
    for (sql,) in others:
        conn.execute(sql)
    broken = conn.execute("PRAGMA foreign_key_check").fetchall()
    if broken:
        raise SchemaError(f"rebuilding {table!r} would break {len(broken)} foreign key reference(s)")


def apply_start_statuses(conn: sqlite3.Connection) -> None:
    """Sessions written once at their start: the statuses ``starting`` and ``refused``."""

    def change(sql: str) -> str:
        return sql.replace(f"CHECK (status IN ({STATUSES_V3}))", f"CHECK (status IN ({STATUSES_V10}))", 1)

    rebuild_table(conn, "sessions", change)
