"""A throwaway PostgreSQL cluster for the tests: Debian's initdb and pg_ctl, as an unprivileged user.

The cluster lives in a temporary folder owned by the user that runs it (``postgres``,
or ``nobody`` when there is no such user, when the tests run as root; the current user
otherwise), listens on 127.0.0.1 on a free port and on a unix socket in that folder, and
is removed at the end. The login the tests use (``orthosis``, with a password) goes
through TCP with SCRAM, as a clinic's devices would; the superuser ``postgres`` comes in
through the socket (trust) to create databases, revoke rights and stop the server.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from testbed.servers import free_port

PASSWORD = "s3cret-Pa55-word"
USER = "orthosis"


def find_bin_dir() -> Path | None:
    """The folder of ``initdb`` and ``pg_ctl``: ``ORTHOSIS_PG_BIN``, Debian's newest, or the PATH."""
    given = os.environ.get("ORTHOSIS_PG_BIN")
    candidates = [Path(given)] if given else []
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(Path(p).parent.name), reverse=True)
    candidates += [Path(p) for p in versions]
    found = shutil.which("initdb")
    if found:
        candidates.append(Path(found).parent)
    for folder in candidates:
        if (folder / "initdb").is_file() and (folder / "pg_ctl").is_file():
            return folder
    return None


def _run_as() -> str | None:
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        try:
            pwd.getpwnam(name)
            return name
        except KeyError:
            continue
    raise RuntimeError("running as root and no unprivileged user (postgres, nobody) to run PostgreSQL")


class PgCluster:
    """A PostgreSQL server of its own (start, stop, SQL as superuser, databases for tests)."""

    def __init__(self, bin_dir: Path) -> None:
        self.bin_dir = bin_dir
        self.user = _run_as()
        self.root = Path(tempfile.mkdtemp(prefix="orthosis-pg-"))
        self.data = self.root / "data"
        self.socket_dir = self.root
        self.port = free_port()
        self._databases = 0
        if self.user is not None:
            info = pwd.getpwnam(self.user)
            os.chown(self.root, info.pw_uid, info.pw_gid)

    def _cmd(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(self.bin_dir / args[0]), *args[1:]],
            user=self.user,
            cwd=self.root,
            capture_output=True,
            text=True,
            check=check,
            timeout=120,
        )

    def init(self, *, durable: bool = False) -> None:
        """initdb, the configuration, start, the test login.

        Args:
            durable: Keep PostgreSQL's fsync (for benchmarks); the tests turn it off, as
                nothing must survive a power cut here. Commits stay synchronous either
                way: the fault tests kill the server with SIGKILL, and an acknowledged
                commit must survive that (with ``synchronous_commit = off`` it may not).
        """
        self._cmd("initdb", "-D", str(self.data), "-U", "postgres", "--auth-local=trust", "--auth-host=scram-sha-256",
                  "-E", "UTF8", "--no-instructions")  # fmt: skip
        with open(self.data / "postgresql.conf", "a", encoding="utf-8") as conf:
            conf.write(
                f"listen_addresses = '127.0.0.1'\nport = {self.port}\nunix_socket_directories = '{self.socket_dir}'\n"
                "shared_buffers = 128MB\nmax_connections = 60\nlog_min_messages = warning\n"
                + ("" if durable else "fsync = off\nfull_page_writes = off\n")
            )
        self.start()
        self.admin(f"CREATE ROLE {USER} LOGIN PASSWORD '{PASSWORD}' CREATEDB")

    def start(self) -> None:
        """Start the server (and wait until it accepts connections)."""
        self._cmd("pg_ctl", "-D", str(self.data), "-l", str(self.root / "server.log"), "-w", "-t", "60", "start")

    def stop(self, mode: str = "fast") -> None:
        """Stop the server (``fast``: connections are cut, transactions rolled back)."""
        self._cmd("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "-t", "60", "stop", check=False)

    def destroy(self) -> None:
        """Stop and remove the cluster."""
        self.stop("immediate")
        shutil.rmtree(self.root, ignore_errors=True)

    def admin_conninfo(self, dbname: str = "postgres") -> str:
        """The superuser's connection string (unix socket, trust)."""
        return f"host={self.socket_dir} port={self.port} user=postgres dbname={dbname}"

    def admin(self, sql: str, dbname: str = "postgres") -> list[tuple[Any, ...]]:
        """Run one statement as superuser; its rows (empty for commands)."""
        import psycopg

        with psycopg.connect(self.admin_conninfo(dbname), autocommit=True) as conn:
            cursor = conn.execute(sql)
            return list(cursor.fetchall()) if cursor.description else []

    def url(self, dbname: str, *, password: bool = True) -> str:
        """The test login's URL over TCP (with the password unless told otherwise)."""
        secret = f":{PASSWORD}" if password else ""
        return f"postgresql://{USER}{secret}@127.0.0.1:{self.port}/{dbname}"

    def new_database(self) -> str:
        """A new empty database owned by the test login; its name."""
        self._databases += 1
        name = f"clinic_{os.getpid()}_{self._databases}"
        self.admin(f"CREATE DATABASE {name} OWNER {USER}")
        return name

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """Wait until the server accepts connections again."""
        import psycopg

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                psycopg.connect(self.admin_conninfo(), connect_timeout=2).close()
                return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)


@contextmanager
def running_cluster(*, durable: bool = False) -> Iterator[PgCluster]:
    """A started cluster, removed at the end.

    Raises:
        RuntimeError: No PostgreSQL binaries (see :func:`find_bin_dir`).
    """
    bin_dir = find_bin_dir()
    if bin_dir is None:
        raise RuntimeError("PostgreSQL binaries not found")
    cluster = PgCluster(bin_dir)
    try:
        cluster.init(durable=durable)
        yield cluster
    finally:
        cluster.destroy()
