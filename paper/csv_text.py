"""CSV text of a float table, ``%.10g`` per value, byte for byte what ``np.savetxt`` writes.

Formatting millions of values one Python ``%`` at a time costs about 0.45 us each (1.3 s
for the reproduction's 48 runs). With numba installed a compiled formatter writes them
instead: each value is scaled to ten significant digits in double precision and rounded;
a value whose scaled form lies within a few units in the last place of a rounding tie
(where the double product could round the other way than the exact decimal value), or
whose scale needs a power of ten beyond 1e22 (not exact in a double), is marked, and its
row is formatted by Python instead. The output is therefore always Python's ``%.10g``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from paper.csv_number_format import PRECISION


def format_rows_python(data: npt.NDArray[np.float64]) -> bytes:
    """Rows of ``data`` as CSV lines (``%.10g``, comma-separated, newline-terminated)."""
    fmt = ",".join([f"%.{PRECISION}g"] * data.shape[1])
    return "".join(fmt % tuple(row) + "\n" for row in data.tolist()).encode("ascii")


def format_rows(data: npt.NDArray[np.float64]) -> bytes:
    """Rows of ``data`` as CSV lines, the same bytes as :func:`format_rows_python`.

    Uses the compiled formatter when numba is installed.
    """
    table = np.ascontiguousarray(data, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"expected a 2-D table, got shape {table.shape}")
    if table.size == 0:
        return format_rows_python(table)
    kernel = _kernel()
    if kernel is None:
        return format_rows_python(table)
    buf, ends, python_rows = kernel(table)
    if not python_rows.any():
        return bytes(buf[: ends[-1]])
    parts: list[bytes] = []
    start = 0
    for r in range(table.shape[0]):
        end = int(ends[r])
        parts.append(format_rows_python(table[r : r + 1]) if python_rows[r] else bytes(buf[start:end]))
        start = end
    return b"".join(parts)


_COMPILED: list[Any] = []


def _kernel() -> Any:
    """The compiled formatter, or None without numba (compiled once, cached on disk)."""
    if not _COMPILED:
        try:
            from paper import csv_kernel
        except ImportError:
            _COMPILED.append(None)
        else:
            _COMPILED.append(csv_kernel.format_table)
    return _COMPILED[0]
