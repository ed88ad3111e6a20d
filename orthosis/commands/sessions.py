"""``orthosis sessions list | show ID | export ID --csv FILE``.

:func:`add_parser` adds the ``sessions`` command to the ``orthosis`` parser; every
handler is stored as ``func`` in the namespace and returns the exit code (0 ok, 2 for a
missing id or database, or a bad argument). Errors print one line to stderr, no
traceback.

The database is ``--db PATH``, else ``$ORTHOSIS_DB``, else the user data folder (see
:func:`sessions.paths.default_db_path`). These commands only read; an older file is
migrated on open, and running sessions are never touched (a server may be recording).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sessions.errors import NotFoundError, StoreError
from sessions.models import SessionInfo
from sessions.paths import default_db_path
from sessions.status import SessionStatus
from sessions.store import SessionStore

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

EXIT_OK = 0
EXIT_ERROR = 2


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``sessions`` with its ``list``, ``show`` and ``export`` sub-commands.

    Args:
        subparsers: The result of ``parser.add_subparsers()``.

    Returns:
        The ``sessions`` parser.
    """
    parser = subparsers.add_parser("sessions", help="recorded clinical sessions")
    db_help = f"session database (default: $ORTHOSIS_DB or {default_db_path({})})"
    parser.add_argument("--db", type=Path, default=None, help=db_help)
    # --db is accepted after the command too (`orthosis sessions list --db FILE`).
    db_option = argparse.ArgumentParser(add_help=False)
    db_option.add_argument("--db", type=Path, default=argparse.SUPPRESS, help=db_help)
    commands = parser.add_subparsers(dest="sessions_command", metavar="COMMAND", required=True)

    listing = commands.add_parser("list", help="sessions, newest first", parents=[db_option])
    listing.add_argument("--subject", metavar="CODE", help="only this subject's sessions")
    listing.add_argument("--status", choices=[str(s) for s in SessionStatus])
    listing.add_argument("--controller")
    listing.add_argument("--since", metavar="TIME", help="started at or after (ISO 8601)")
    listing.add_argument("--until", metavar="TIME", help="started before (ISO 8601)")
    listing.add_argument("--limit", type=int, default=50)
    listing.add_argument("--offset", type=int, default=0)
    listing.add_argument("--json", action="store_true", help="JSON instead of a table")
    listing.set_defaults(func=run_list)

    show = commands.add_parser("show", help="one session: configuration, summary, events", parents=[db_option])
    show.add_argument("id", type=int)
    show.add_argument("--json", action="store_true", help="JSON instead of text")
    show.set_defaults(func=run_show)

    export = commands.add_parser("export", help="write a session's samples", parents=[db_option])
    export.add_argument("id", type=int)
    export.add_argument("--csv", required=True, metavar="FILE", help="CSV file ('-': stdout)")
    export.set_defaults(func=run_export)
    return parser


def _error(message: str) -> int:
    print(f"orthosis sessions: error: {message}", file=sys.stderr)
    return EXIT_ERROR


def _db(args: argparse.Namespace) -> Path:
    return Path(args.db).expanduser() if args.db else default_db_path()


def _open(args: argparse.Namespace) -> SessionStore:
    return SessionStore(_db(args), create=False)


def run_list(args: argparse.Namespace) -> int:
    """``sessions list``."""
    db = _db(args)
    if not db.exists():
        print(f"No sessions yet (no database at {db}).")
        return EXIT_OK
    try:
        with _open(args) as store:
            subject_id = store.queries.get_subject_by_code(args.subject).id if args.subject else None
            rows = store.queries.list_sessions(
                subject_id=subject_id,
                status=args.status,
                controller=args.controller,
                since=args.since,
                until=args.until,
                limit=args.limit,
                offset=args.offset,
            )
    except StoreError as exc:
        return _error(str(exc))
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], indent=2))
        return EXIT_OK
    if not rows:
        print("No sessions match.")
        return EXIT_OK
    print(_table([_list_row(r) for r in rows], _LIST_HEADER))
    return EXIT_OK


_LIST_HEADER = (
    "id", "started", "subject", "controller", "trajectory", "backend", "status",
    "duration_s", "rmse_rad", "samples",
)  # fmt: skip


def _list_row(info: SessionInfo) -> tuple[str, ...]:
    return (
        str(info.id),
        info.started_at.astimezone().strftime("%Y-%m-%d %H:%M:%S"),
        info.subject_code or "-",
        info.controller or "-",
        info.trajectory_kind or "-",
        info.backend or "-",
        str(info.status),
        _number(info.duration_s, ".1f"),
        _number(info.summary.rmse_rad, ".5f"),
        str(info.summary.n_samples),
    )


def _number(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _table(rows: Sequence[Sequence[str]], header: Sequence[str]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(line.rstrip() for line in lines)


def run_show(args: argparse.Namespace) -> int:
    """``sessions show ID``."""
    db = _db(args)
    if not db.exists():
        return _error(f"no database at {db}")
    try:
        with _open(args) as store:
            info = store.queries.get_session(args.id)
            events = store.queries.list_events(args.id)
            gaps = store.queries.find_gaps(args.id)
    except NotFoundError:
        return _error(f"no session {args.id} in {db}")
    except StoreError as exc:
        return _error(str(exc))
    if args.json:
        doc: dict[str, Any] = info.to_dict()
        doc["events"] = [e.to_dict() for e in events]
        doc["tick_gaps"] = gaps
        print(json.dumps(doc, indent=2))
        return EXIT_OK
    s = info.summary
    fields = [
        ("session", str(info.id)),
        ("subject", info.subject_code or "-"),
        ("status", str(info.status) + (f" ({info.reason})" if info.reason else "")),
        ("controller", info.controller or "-"),
        ("trajectory", info.trajectory_kind or "-"),
        ("backend", info.backend or "-"),
        ("software", info.software_version or "-"),
        ("started", info.started_at.astimezone().isoformat(timespec="seconds")),
        ("ended", info.ended_at.astimezone().isoformat(timespec="seconds") if info.ended_at else "-"),
        ("duration_s", _number(info.duration_s, ".3f")),
        ("period_s", f"{info.period_s:g}"),
        ("samples", f"{s.n_samples}" + (f" ({len(gaps)} tick gap(s))" if gaps else "")),
        ("rmse_rad", _number(s.rmse_rad, ".6f")),
        ("max_abs_error_rad", _number(s.max_abs_error_rad, ".6f")),
        ("max_abs_torque_nm", _number(s.max_abs_torque_nm, ".3f")),
        ("gain_limit_s", f"kp {s.kp_limit_s:.3f}  ki {s.ki_limit_s:.3f}  kd {s.kd_limit_s:.3f}"),
        ("timing", json.dumps(info.timing, sort_keys=True) if info.timing else "-"),
        ("config", json.dumps(info.config, sort_keys=True)),
    ]
    width = max(len(k) for k, _ in fields)
    print("\n".join(f"{k.ljust(width)}  {v}" for k, v in fields))
    print(f"\nevents ({len(events)})")
    if events:
        rows = [(str(e.tick), f"{e.t_s:.3f}", str(e.kind), e.reason) for e in events]
        print(_table(rows, ("tick", "t_s", "kind", "reason")))
    return EXIT_OK


def run_export(args: argparse.Namespace) -> int:
    """``sessions export ID --csv FILE``."""
    db = _db(args)
    if not db.exists():
        return _error(f"no database at {db}")
    try:
        with _open(args) as store:
            store.queries.get_session(args.id)  # fail before creating the output file
            if args.csv == "-":
                count = store.queries.export_csv(args.id, sys.stdout)
            else:
                count = store.queries.export_csv(args.id, Path(args.csv).expanduser())
    except NotFoundError:
        return _error(f"no session {args.id} in {db}")
    except (StoreError, OSError) as exc:
        return _error(str(exc))
    if args.csv != "-":
        print(f"wrote {count} samples of session {args.id} to {args.csv}")
    return EXIT_OK
