"""``orthosis demo``: the dashboard on the simulated leg, with a demo database.

The same server as ``orthosis serve``, on the ``sim`` backend, with the paper's two
subjects ready. The database is ``<--out>/orthosis-demo.sqlite3`` (default
``out/demo``), never the clinical one; ``--db`` overrides it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from orthosis.commands.serve import add_server_options, run_server
from server.settings import settings_from_env

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

DEMO_DB_NAME = "orthosis-demo.sqlite3"
DEMO_DIR = "out/demo"


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``demo`` to ``orthosis``'s sub-commands."""
    p = subparsers.add_parser("demo", help="run the dashboard on the simulated leg (subjects A and B ready)")
    p.add_argument("--out", default=DEMO_DIR, metavar="DIR", help=f"folder of the demo database (default {DEMO_DIR})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_server_options(p)
    p.set_defaults(func=cmd_demo)
    return p


def cmd_demo(args: argparse.Namespace) -> int:
    """``orthosis demo``."""
    db = Path(args.out or DEMO_DIR) / DEMO_DB_NAME
    base = settings_from_env().with_updates(backend="sim", db_path=db, demo_subjects=True)
    return run_server(args, base)
