"""``orthosis reproduce --out DIR``: the paper's experiments in simulation, and a report."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``reproduce`` to ``orthosis``'s sub-commands."""
    p = subparsers.add_parser("reproduce", help="run the paper's experiments in simulation and write a report")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--tracking-duration",
        type=float,
        default=None,
        metavar="S",
        help="length of each tracking run in s (default 10)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_reproduce)
    return p


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run every experiment, write the files, print the tables and the claims' verdicts."""
    from orthosis.progress import ProgressBar
    from orthosis.reproduce import ReproductionConfig, run_reproduction
    from orthosis.reproduce.report import rmse_table_text, safety_table_text

    if args.tracking_duration is None:
        config = ReproductionConfig()
    else:
        config = ReproductionConfig(tracking_duration_s=args.tracking_duration)
    results = run_reproduction(args.out, progress=None if args.quiet else ProgressBar(), config=config)
    print(rmse_table_text(results))
    print()
    print(safety_table_text(results))
    claims = results["claims"]
    for preset in ("default", "paper"):
        held = sum(1 for c in claims if c["verdicts"][preset]["held"])
        print(f"claims holding ({preset} preset): {held} of {len(claims)}")
    print(f"report: {Path(args.out) / 'report.md'}")
    return 0
