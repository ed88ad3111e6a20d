"""``python -m server [options]``: the same as ``orthosis serve``."""

from __future__ import annotations

import argparse
import sys

from server.cli import add_server_commands


def main(argv: list[str] | None = None) -> int:
    """Parse the serve options and run the server."""
    parser = argparse.ArgumentParser(prog="python -m server")
    sub = parser.add_subparsers(dest="command")
    add_server_commands(sub)
    args = parser.parse_args(["serve", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
