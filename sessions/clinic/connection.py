"""Connecting to the clinic database the libpq way, and keeping credentials out of every text.

The setting is a libpq connection string: a URL (``postgresql://user@host:5432/clinic?
sslmode=verify-full``), ``key=value`` pairs, or ``postgresql://`` alone; libpq fills in
what it does not say from the ``PG*`` environment variables (``PGHOST``, ``PGPASSWORD``,
``PGSSLMODE``...), the password file (``~/.pgpass`` or ``PGPASSFILE``) and the service
file, as every PostgreSQL client does.

A password may be in the string; it never leaves this module: :func:`describe` gives
``user@host:port/dbname`` for status and logs, and :func:`scrub` takes the string and
its password out of any message (psycopg's errors can quote the connection string).
"""

from __future__ import annotations

import re
from typing import Any

from sessions.errors import StoreError

CONNECT_TIMEOUT_S = 5
"""How long a connection attempt waits for the server."""


class ClinicUnavailableError(StoreError):
    """The clinic database cannot be reached or refused the operation (the message is scrubbed)."""


def _psycopg() -> Any:
    try:
        import psycopg
    except ImportError:
        raise ClinicUnavailableError("the clinic database needs psycopg: pip install 'knee-orthosis[clinic]'") from None
    return psycopg


def is_postgres_url(text: str) -> bool:
    """True for ``postgresql://`` and ``postgres://`` URLs."""
    return text.startswith(("postgresql://", "postgres://"))


def _params(conninfo: str) -> dict[str, str]:
    try:
        return dict(_psycopg().conninfo.conninfo_to_dict(conninfo))
    except ClinicUnavailableError:
        raise
    except Exception:
        return {}


def describe(conninfo: str) -> str:
    """``user@host:port/dbname`` of a connection string (no password; libpq defaults left out)."""
    params = _params(conninfo)
    user = f"{params['user']}@" if params.get("user") else ""
    host = params.get("host") or params.get("hostaddr") or "(default host)"
    port = f":{params['port']}" if params.get("port") else ""
    dbname = params.get("dbname") or "(default database)"
    return f"{user}{host}{port}/{dbname}"


def scrub(text: str, conninfo: str) -> str:
    """``text`` without the connection string and without its password."""
    secrets = [conninfo]
    password = _params(conninfo).get("password")
    if password:
        secrets.append(password)
    for secret in sorted(secrets, key=len, reverse=True):
        if secret:
            text = text.replace(secret, "***")
    return re.sub(r"password\s*=\s*\S+", "password=***", text)


def connect(conninfo: str, *, read_only: bool = False, autocommit: bool = False) -> Any:
    """Open a psycopg connection (the caller closes it).

    Args:
        conninfo: A libpq connection string or URL.
        read_only: Every transaction of the connection is read-only
            (``default_transaction_read_only``): no statement can change the database.
        autocommit: Autocommit mode (for the readers: no transaction is left open).

    Raises:
        ClinicUnavailableError: The server cannot be reached or refused the login (scrubbed message).
    """
    psycopg = _psycopg()
    options = "-c default_transaction_read_only=on" if read_only else None
    try:
        conn = psycopg.connect(
            conninfo,
            connect_timeout=CONNECT_TIMEOUT_S,
            autocommit=autocommit,
            options=options,
            application_name="orthosis",
        )
    except psycopg.Error as exc:
        raise ClinicUnavailableError(f"cannot connect to the clinic database: {scrub(str(exc), conninfo)}") from None
    return conn


def failure_text(exc: BaseException, conninfo: str) -> str:
    """A short, scrubbed description of a database failure for status and logs."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return scrub(text, conninfo)
