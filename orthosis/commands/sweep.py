"""``orthosis sweep --config sweep.toml --out DIR [--cluster tcp://HOST:PORT] [--resume]``.

Registered by :func:`add_parser` on the ``orthosis`` parser. Bad input prints one
line ``error: <field>: <reason>`` and exits with status 2 before anything runs; Ctrl+C
keeps the finished chunks and says how to resume (status 130).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

from control_core.validation import ParameterError

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s/:]+(:\d+)?$")


def add_parser(subparsers: Any) -> None:
    """Add ``sweep`` to the ``orthosis`` subcommands."""
    p = subparsers.add_parser(
        "sweep", help="run a Monte Carlo (or Sobol) sweep of the four laws over patients and devices"
    )
    p.add_argument("--config", required=True, metavar="SWEEP.toml", help="the sweep's configuration (TOML)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder: Parquet dataset, figures, report.md")
    p.add_argument("--cluster", default=None, metavar="tcp://HOST:PORT", help="run the chunks on this Dask scheduler")
    p.add_argument("--resume", action="store_true", help="continue the sweep in DIR, skipping finished chunks")
    p.add_argument("--backend", default="auto", choices=("auto", "numba", "numpy"), help="batch simulator back end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)


def _error(field: str, reason: str) -> int:
    print(f"error: {field}: {reason}", file=sys.stderr)
    return EXIT_USAGE


def _connect(address: str) -> Any:
    if not _ADDRESS.match(address):
        raise ParameterError("--cluster", f"expected an address like tcp://host:8786, got {address!r}")
    from distributed import Client

    try:
        return Client(address, timeout="10s")  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError) as exc:
        raise ParameterError("--cluster", f"cannot reach the scheduler at {address}: {exc}") from None


class _Bar:
    """A rich progress bar on stderr fed by the sweep's progress callback."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("chunks"), TimeElapsedColumn(),
            TimeRemainingColumn(), console=Console(stderr=True),
        )  # fmt: skip
        self.task = self.progress.add_task("sweep", total=None)

    def __enter__(self) -> _Bar:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def __call__(self, done: int, total: int, label: str) -> None:
        self.progress.update(self.task, completed=done, total=total)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run the sweep of ``args.config`` into ``args.out``."""
    from sweeps import store
    from sweeps.budget import check_memory
    from sweeps.config import load_config
    from sweeps.runner import run_sweep

    client = None
    try:
        config = load_config(args.config)
        check_memory(config)
        if args.cluster:
            client = _connect(args.cluster)
        store.prepare(Path(args.out), config, resume=args.resume)
        try:
            if args.quiet:
                result = run_sweep(config, args.out, client=client, resume=args.resume, backend=args.backend)
            else:
                with _Bar() as bar:
                    result = run_sweep(
                        config, args.out, client=client, progress=bar, resume=args.resume, backend=args.backend
                    )
        except KeyboardInterrupt:
            kept = len(store.done_chunks(Path(args.out)))
            print(f"interrupted: {kept} of {config.n_chunks} chunks kept in {args.out}; run the same command with "
                  "--resume to continue", file=sys.stderr)  # fmt: skip
            return EXIT_INTERRUPTED
    except ParameterError as exc:
        return _error(exc.field, exc.reason)
    finally:
        if client is not None:
            client.close()
    s = result.summary
    for pop, row in s["p_beats"].items():
        parts = [f"{k.replace('_', ' ')} {100 * v:.1f} %" for k, v in row.items() if v is not None]
        print(f"{pop}: {', '.join(parts)}")
    print(f"{result.table.num_rows} rows in {result.out_dir / store.CASES_DIR}; report: {result.report_path}")
    return EXIT_OK
