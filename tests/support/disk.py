"""A small real filesystem (tmpfs) to fill up: the disk-full tests run on it.

Mounting needs root (CI and the developers' machines run as root); elsewhere the tests
that use :func:`small_disk` are skipped.
"""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def small_disk(where: Path, size_mib: int = 8) -> Iterator[Path]:
    """A tmpfs of ``size_mib`` MiB mounted at ``where`` (unmounted afterwards)."""
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("mounting a small filesystem needs root")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_mib}m,mode=0700", "tmpfs", str(where)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def fill(folder: Path, name: str = "filler") -> Path:
    """Write zeros into ``folder/name`` until the filesystem is full; returns the file."""
    path = folder / name
    block = b"\0" * 65536
    with path.open("ab", buffering=0) as f:
        for size in (65536, 4096, 512, 1):
            while True:
                try:
                    f.write(block[:size])
                except OSError as exc:
                    if exc.errno != errno.ENOSPC:
                        raise
                    break
    return path
