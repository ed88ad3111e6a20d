"""The compiled ``%.10g`` formatter of :mod:`paper.csv_text` (numba).

Importing this module needs numba. Every value is written as Python's ``%.10g`` writes
it, or its row is marked for Python to format (see :mod:`paper.csv_text`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from paper.csv_number_format import MAX_CHARS, PRECISION, TIE_MARGIN

_POW10 = np.array([10.0**k for k in range(23)])
"""Powers of ten that are exact in a double."""

_LOW = 10.0 ** (PRECISION - 1)
_HIGH = 10.0**PRECISION
_MINUS, _DOT, _ZERO, _E, _PLUS, _COMMA, _NEWLINE = 45, 46, 48, 101, 43, 44, 10


@njit(cache=True)
def _scaled(a: float) -> tuple[int, int, bool]:
    """``a`` > 0 as ``(digits, exponent, ok)``: ``digits`` has PRECISION digits, rounded to nearest."""
    e = math.floor(math.log10(a))
    y = 0.0
    for _ in range(3):
        s = PRECISION - 1 - e
        if s > 22 or s < -22:
            return 0, 0, False
        y = a * _POW10[s] if s >= 0 else a / _POW10[-s]
        if y < _LOW:
            e -= 1
        elif y >= _HIGH:
            e += 1
        else:
            break
    if not _LOW <= y < _HIGH:
        return 0, 0, False
    d = math.floor(y)
    f = y - d
    if abs(f - 0.5) < TIE_MARGIN:
        return 0, 0, False
    digits = int(d) + (1 if f > 0.5 else 0)
    if digits == int(_HIGH):
        digits = int(_LOW)
        e += 1
    return digits, e, True


@njit(cache=True)
def _value(out: np.ndarray, pos: int, x: float, dg: np.ndarray) -> tuple[int, bool]:
    """Write ``x`` as ``%.10g`` at ``out[pos]`` (``dg``: scratch); returns the new position and whether it was exact."""
    if math.isnan(x):
        out[pos], out[pos + 1], out[pos + 2] = 110, 97, 110
        return pos + 3, True
    if math.copysign(1.0, x) < 0.0:
        out[pos] = _MINUS
        pos += 1
    if math.isinf(x):
        out[pos], out[pos + 1], out[pos + 2] = 105, 110, 102
        return pos + 3, True
    if x == 0.0:
        out[pos] = _ZERO
        return pos + 1, True
    digits, e, ok = _scaled(abs(x))
    if not ok:
        return pos, False
    u = np.uint64(digits)
    ten = np.uint64(10)
    for j in range(PRECISION - 1, -1, -1):
        q = u // ten  # unsigned: a multiply and a shift, no sign fix-ups
        dg[j] = np.uint8(_ZERO + (u - q * ten))
        u = q
    last = PRECISION - 1
    while dg[last] == _ZERO:
        last -= 1
    if -4 <= e < PRECISION:
        if e >= 0:
            for j in range(e + 1):
                out[pos] = dg[j]
                pos += 1
            first_frac = e + 1
        else:
            out[pos], out[pos + 1] = _ZERO, _DOT
            pos += 2
            for _ in range(-e - 1):
                out[pos] = _ZERO
                pos += 1
            first_frac = 0
        if last >= first_frac:
            if e >= 0:
                out[pos] = _DOT
                pos += 1
            for j in range(first_frac, last + 1):
                out[pos] = dg[j]
                pos += 1
        return pos, True
    out[pos] = dg[0]
    pos += 1
    if last >= 1:
        out[pos] = _DOT
        pos += 1
        for j in range(1, last + 1):
            out[pos] = dg[j]
            pos += 1
    out[pos] = _E
    out[pos + 1] = _MINUS if e < 0 else _PLUS
    pos += 2
    ae = abs(e)
    if ae >= 100:
        out[pos] = _ZERO + ae // 100
        pos += 1
    out[pos], out[pos + 1] = _ZERO + (ae // 10) % 10, _ZERO + ae % 10
    return pos + 2, True


@njit(cache=True)
def format_table(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSV bytes of ``t`` (rows, columns); returns ``(buffer, row ends, rows left to Python)``."""
    n, m = t.shape
    out = np.empty(n * m * MAX_CHARS, dtype=np.uint8)
    ends = np.empty(n, dtype=np.int64)
    python_rows = np.zeros(n, dtype=np.bool_)
    dg = np.empty(PRECISION, dtype=np.uint8)
    pos = 0
    for r in range(n):
        for c in range(m):
            if c:
                out[pos] = _COMMA
                pos += 1
            pos, ok = _value(out, pos, t[r, c], dg)
            if not ok:
                python_rows[r] = True
        out[pos] = _NEWLINE
        pos += 1
        ends[r] = pos
    return out, ends, python_rows
