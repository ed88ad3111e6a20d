"""A textual progress bar for long commands (on stderr)."""

from __future__ import annotations

import sys
from typing import TextIO


class ProgressBar:
    """A progress bar on a stream: redrawn in place on a terminal, one line per step otherwise."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int, label: str) -> None:
        frac = done / total if total else 1.0
        filled = round(self.width * frac)
        bar = "#" * filled + "-" * (self.width - filled)
        text = f"[{bar}] {done:>3}/{total} {label}"
        if self.tty:
            end = "\n" if done >= total else ""
            self.stream.write(f"\r{text:<80}{end}")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
