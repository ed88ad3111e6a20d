"""The ``orthosis`` console script.

Commands: ``serve``, ``demo``, ``sessions``, ``hardware``, ``reproduce``, ``simulate``,
``sweep``, ``identify`` (one module each in :mod:`orthosis.commands`). Every command's
handler takes the parsed arguments and returns an exit code. Bad parameters print
``error: <field>: <reason>`` on stderr and exit with status 2; no traceback is shown
for them.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from control_core.validation import ParameterError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

COMMANDS = ("serve", "demo", "sessions", "hardware", "reproduce", "simulate", "sweep", "identify")
"""The commands (each a module of :mod:`orthosis.commands`), in the order ``--help`` lists them."""

Handler = Callable[[argparse.Namespace], int]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors read ``error: <field>: <reason>`` (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        match = re.match(r"argument ([^:]+): (.*)", message, re.DOTALL)
        if match:
            field, reason = match.group(1).split("/")[-1], match.group(2)
        else:
            field, reason = self.prog, message
        self.exit(EXIT_USAGE, f"error: {field}: {reason}\n(see '{self.prog} --help')\n")


def _print_error(field: str, reason: str) -> None:
    print(f"error: {field}: {reason}", file=sys.stderr)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every command, or with command ``only``; each sets ``func`` (args -> exit code).

    With ``only``, the other commands' modules are not imported: running ``reproduce``
    does not pay for the server's and the database's imports (about 0.2 s).
    """
    parser = _Parser(prog="orthosis", description="Powered knee orthosis: controller, simulation and dashboard.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        if only is None or name == only:
            importlib.import_module(f"orthosis.commands.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the command, return its exit code."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_list[0] if args_list and args_list[0] in COMMANDS else None)
    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:  # --help, or a usage error already printed by the parser
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    func: Handler | None = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return func(args)
    except ParameterError as exc:
        _print_error(exc.field, exc.reason)
        return EXIT_USAGE
    except ValueError as exc:
        _print_error("value", str(exc))
        return EXIT_USAGE
    except FloatingPointError as exc:
        _print_error("simulation", str(exc))
        return EXIT_FAILURE
    except OSError as exc:
        _print_error(str(exc.filename or "file"), exc.strerror or str(exc))
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
