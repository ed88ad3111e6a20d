"""CSV export of samples, streamed chunk by chunk, optionally with the tracking error and metadata.

The session export (the page's "Export CSV", ``GET /api/sessions/{id}/export.csv``)
starts with commented metadata lines (``# key: "value"``; JSON for the limits), then the
header: the sample fields and ``error_rad`` (``q_des_rad - q_rad``). Readers skip the
comments (``pandas.read_csv(path, comment="#")``, ``numpy.genfromtxt(path, comments="#")``).

Metadata values are text, never markup or formulas (:func:`metadata_value`): each is
quoted (``"`` doubled inside), every line break a reader could split on (CR, LF, VT,
FF, FS, GS, RS, NEL, U+2028, U+2029) is written as its escape (``\\n``, ``\\u2028``...,
a backslash as ``\\\\``), so a value always stays on its comment line; and a value or
a comma-separated part of it that begins with ``=``, ``+``, ``-``, ``@``, a tab or a CR
(what a spreadsheet would run as a formula) starts with ``'``. :func:`read_metadata`
reads the lines back.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from typing import IO, Any

import numpy as np

from control_core.contract import ANALOG_FIELDS, SAMPLE_FIELDS, error_rad
from sessions.models import SessionInfo, SessionNotes
from sessions.storage.layout import ChunkColumns

_ROW_FORMAT = "%d,%r," + ",".join(["%.9g"] * len(ANALOG_FIELDS)) + ",%d"
_Q_DES = ANALOG_FIELDS.index("q_des_rad")
_Q = ANALOG_FIELDS.index("q_rad")

ERROR_FIELD = "error_rad"
"""The derived column of the session export."""

_BREAKS = {
    "\\": "\\\\",
    "\r": "\\r",
    "\n": "\\n",
    "\x0b": "\\v",
    "\x0c": "\\f",
    "\x1c": "\\x1c",
    "\x1d": "\\x1d",
    "\x1e": "\\x1e",
    "\x85": "\\x85",
    "\u2028": "\\u2028",
    "\u2029": "\\u2029",
}
_BREAK_RE = re.compile("|".join(re.escape(c) for c in _BREAKS))
_UNBREAK_RE = re.compile("|".join(re.escape(e) for e in sorted(_BREAKS.values(), key=len, reverse=True)))
_UNBREAKS = {v: k for k, v in _BREAKS.items()}
_FORMULA_START = re.compile(r"(^|,)(?=[=+\-@\t\r])")


def metadata_value(value: Any) -> str:
    """A metadata value as written: escaped, neutralised and quoted (see the module docstring)."""
    text = _BREAK_RE.sub(lambda m: _BREAKS[m.group(0)], str(value))
    if not isinstance(value, int | float):  # a number is written as the number it is
        text = _FORMULA_START.sub(lambda m: m.group(1) + "'", text)
    return '"' + text.replace('"', '""') + '"'


def read_metadata(lines: Iterable[str]) -> dict[str, str]:
    """The metadata of an export's comment lines, as written by :func:`csv_metadata` (values unescaped).

    The ``'`` put before a formula-like start is kept: it is part of what was written.
    """
    out: dict[str, str] = {}
    for line in lines:
        if not line.startswith("# "):
            continue
        key, sep, quoted = line[2:].rstrip("\n").partition(": ")
        if not sep:
            out[key] = ""
            continue
        inner = quoted[1:-1].replace('""', '"') if quoted.startswith('"') and quoted.endswith('"') else quoted
        out[key] = _UNBREAK_RE.sub(lambda m: _UNBREAKS[m.group(0)], inner)
    return out


def csv_header(with_error: bool = False) -> str:
    """The header line (with its newline)."""
    return ",".join((*SAMPLE_FIELDS, ERROR_FIELD) if with_error else SAMPLE_FIELDS) + "\n"


def csv_rows(cols: ChunkColumns, with_error: bool = False) -> str:
    """The rows of one chunk: ``t_s`` exact (``repr``), float32-stored values with 9 digits, NaN as ``nan``."""
    columns: list[list[Any]] = [cols.tick.tolist(), cols.t_s.tolist(), *(c.tolist() for c in cols.analog)]
    columns.append(cols.flags.tolist())
    if with_error:
        error = error_rad(cols.analog[_Q_DES].astype(np.float64), cols.analog[_Q].astype(np.float64))
        lines = [_ROW_FORMAT % tuple(row) + f",{e:.9g}\n" for *row, e in zip(*columns, error.tolist(), strict=True)]
    else:
        lines = [_ROW_FORMAT % row + "\n" for row in zip(*columns, strict=True)]
    return "".join(lines)


def write_csv(
    chunks: Iterable[ChunkColumns], handle: IO[str], *, metadata: Sequence[str] = (), with_error: bool = False
) -> int:
    """Write the metadata lines, the header and every sample of ``chunks`` to ``handle``.

    Only one chunk is in memory at a time. Columns are :data:`SAMPLE_FIELDS` (and
    ``error_rad`` when ``with_error``).

    Returns:
        The number of samples written.
    """
    handle.write("".join(metadata))
    handle.write(csv_header(with_error))
    count = 0
    for cols in chunks:
        handle.write(csv_rows(cols, with_error))
        count += len(cols.tick)
    return count


def csv_metadata(info: SessionInfo, notes: SessionNotes | None = None) -> list[str]:
    """The commented lines that open a session's export (each ``# key: value\\n``)."""
    cfg = info.config
    controller = cfg.get("controller") or {}
    protocol = cfg.get("protocol") or {}
    lines: list[tuple[str, Any]] = [
        ("knee orthosis session export", ""),
        ("session", info.id),
        ("patient", info.subject_code or ""),
        ("started", info.started_at.isoformat()),
        ("ended", info.ended_at.isoformat() if info.ended_at else ""),
        ("outcome", str(info.status)),
        ("reason", info.reason),
        ("protocol", protocol.get("name", "")),
        ("control law", controller.get("kind", info.controller or "")),
        ("backend", info.backend or ""),
        ("trajectory", json.dumps(cfg.get("trajectory") or {}, sort_keys=True)),
        ("controller", json.dumps(controller, sort_keys=True)),
        ("safety limits", json.dumps(cfg.get("safety") or {}, sort_keys=True)),
        ("torque limit nm", cfg.get("torque_limit_nm", "")),
        ("rmse rad", info.summary.rmse_rad if info.summary.rmse_rad is not None else ""),
    ]
    if notes is not None and notes.updated_at is not None:
        lines += [
            ("borg cr10", "" if notes.borg_cr10 is None else notes.borg_cr10),
            ("pain nrs", "" if notes.pain_nrs is None else notes.pain_nrs),
            ("therapist", notes.therapist_initials),
            ("note", notes.note),
        ]
    lines.append(("units", "t_s s; angles rad; qd_rad_s rad/s; tau_nm N m; error_rad = q_des_rad - q_rad"))
    return [f"# {key}: {metadata_value(value)}\n" if value != "" else f"# {key}\n" for key, value in lines]
