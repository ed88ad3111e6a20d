"""CSV export of samples, streamed chunk by chunk, optionally with the tracking error and metadata.

The session export (the page's "Export CSV", ``GET /api/sessions/{id}/export.csv``)
starts with commented metadata lines (``# key: value``; JSON for the limits), then the
header: the sample fields and ``error_rad`` (``q_des_rad - q_rad``). Readers skip the
comments (``pandas.read_csv(path, comment="#")``, ``numpy.genfromtxt(path, comments="#")``).
"""

from __future__ import annotations

import json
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
            ("note", notes.note.replace("\n", " ")),
        ]
    lines.append(("units", "t_s s; angles rad; qd_rad_s rad/s; tau_nm N m; error_rad = q_des_rad - q_rad"))
    return [f"# {key}: {value}\n" if value != "" else f"# {key}\n" for key, value in lines]
