"""CSV export of samples, streamed chunk by chunk."""

from __future__ import annotations

from collections.abc import Iterable
from typing import IO

from control_core.contract import ANALOG_FIELDS, SAMPLE_FIELDS
from sessions.storage.layout import ChunkColumns

_ROW_FORMAT = "%d,%r," + ",".join(["%.9g"] * len(ANALOG_FIELDS)) + ",%d\n"


def write_csv(chunks: Iterable[ChunkColumns], handle: IO[str]) -> int:
    """Write the header and every sample of ``chunks`` to ``handle``.

    Only one chunk is in memory at a time. Columns are :data:`SAMPLE_FIELDS`; ``t_s``
    is written with ``repr`` (exact float64), float32-stored values with ``%.9g``
    (9 significant digits round-trip any float32), NaN as ``nan``.

    Returns:
        The number of samples written.
    """
    handle.write(",".join(SAMPLE_FIELDS) + "\n")
    count = 0
    for cols in chunks:
        rows = zip(
            cols.tick.tolist(),
            cols.t_s.tolist(),
            *(column.tolist() for column in cols.analog),
            cols.flags.tolist(),
            strict=True,
        )
        handle.write("".join(_ROW_FORMAT % row for row in rows))
        count += len(cols.tick)
    return count
