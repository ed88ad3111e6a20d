"""``orthosis reproduce --out DIR``: the paper's experiments in simulation, and a report."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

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
    p.add_argument("--subject-db", type=Path, default=None, metavar="DB", help="session database holding --subject")
    p.add_argument("--subject", default=None, metavar="CODE", help="a stored subject simulated in place of --as")
    p.add_argument("--as", dest="as_preset", default="A", choices=("A", "B"), help="preset it replaces (default A)")
    p.set_defaults(func=cmd_reproduce)
    return p


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run every experiment, write the files, print the tables and the claims' verdicts."""
    from control_core.validation import ParameterError
    from orthosis.progress import ProgressBar
    from orthosis.reproduce import ReproductionConfig, run_reproduction
    from orthosis.reproduce.report import rmse_table_text, safety_table_text
    from orthosis.stored_subject import load_stored_subject

    changes: dict[str, Any] = {}
    if args.tracking_duration is not None:
        changes["tracking_duration_s"] = args.tracking_duration
    if (args.subject is None) != (args.subject_db is None):
        raise ParameterError("--subject", "--subject and --subject-db go together")
    if args.subject is not None:
        subject, provenance = load_stored_subject(args.subject_db, args.subject)
        print(f"subject {subject.code} from {args.subject_db} as {args.as_preset}: model {provenance}")
        changes["subjects"] = ((args.as_preset, subject),)
    config = ReproductionConfig(**changes)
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
