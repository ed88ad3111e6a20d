"""Min/max overview of each chunk, and the bucket reduction behind plot decimation.

Decoding every sample of a 10-minute session (600 000 samples, ~10 MB of zlib) takes
~70 ms, too slow for a plot fetch. So next to each chunk the recorder stores an overview
(``sample_overview`` row): the samples are grouped by ``tick // OVERVIEW_STEP_TICKS``
(groups aligned on absolute ticks, so a group cut by a chunk boundary is simply two
entries) and each entry keeps, per field of :data:`OVERVIEW_FIELDS`, the minimum, the
maximum and whether the minimum came first; plus its first/last tick and time and the
OR of its flags. A plot of N points of a long session then reads ~1/100 of the data.

The same reduction (:func:`reduce_entries`) runs on raw samples (one entry per sample)
for sessions too short for the overview, so both paths give the same kind of output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from control_core.contract import ANALOG_FIELDS, error_rad

OVERVIEW_STEP_TICKS = 100
"""Ticks per overview group (0.1 s at 1 kHz)."""

OVERVIEW_FIELDS: tuple[str, ...] = (*ANALOG_FIELDS[:2], "error_rad", *ANALOG_FIELDS[2:])
"""Fields kept in the overview and in decimated output; ``error_rad = q_des_rad - q_rad``."""

_FROM_ANALOG = [(ANALOG_FIELDS.index(f) if f != "error_rad" else -1) for f in OVERVIEW_FIELDS]
_Q_DES = ANALOG_FIELDS.index("q_des_rad")
_Q = ANALOG_FIELDS.index("q_rad")


def overview_values(analog: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    """The (10, n) float32 matrix of :data:`OVERVIEW_FIELDS` from the stored analog block."""
    error = error_rad(analog[_Q_DES].astype(np.float64), analog[_Q].astype(np.float64)).astype(np.float32)
    rows = [analog[i] if i >= 0 else error for i in _FROM_ANALOG]
    return np.stack(rows)


@dataclass(frozen=True, slots=True)
class Entries:
    """A sequence of min/max entries in tick order (arrays of equal length E).

    Attributes:
        tick_first, tick_last: int64 first and last tick of each entry.
        t_first_s, t_last_s: float64 times of those ticks.
        flags: uint32 OR of the flags of the entry's samples.
        order: uint16, bit f set when field f's minimum came before its maximum.
        vmin, vmax: float32 (10, E) per-field minimum and maximum (NaN-aware: NaN only
            when every value of the entry is NaN).
    """

    tick_first: npt.NDArray[np.int64]
    tick_last: npt.NDArray[np.int64]
    t_first_s: npt.NDArray[np.float64]
    t_last_s: npt.NDArray[np.float64]
    flags: npt.NDArray[np.uint32]
    order: npt.NDArray[np.uint16]
    vmin: npt.NDArray[np.float32]
    vmax: npt.NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.tick_first)

    @classmethod
    def concatenate(cls, parts: list[Entries]) -> Entries:
        """Join entries of consecutive chunks."""
        if not parts:
            return samples_as_entries(
                np.zeros(0, np.int64),
                np.zeros(0),
                np.zeros((len(OVERVIEW_FIELDS), 0), np.float32),
                np.zeros(0, np.uint32),
            )
        return cls(
            tick_first=np.concatenate([p.tick_first for p in parts]),
            tick_last=np.concatenate([p.tick_last for p in parts]),
            t_first_s=np.concatenate([p.t_first_s for p in parts]),
            t_last_s=np.concatenate([p.t_last_s for p in parts]),
            flags=np.concatenate([p.flags for p in parts]),
            order=np.concatenate([p.order for p in parts]),
            vmin=np.concatenate([p.vmin for p in parts], axis=1),
            vmax=np.concatenate([p.vmax for p in parts], axis=1),
        )


def samples_as_entries(
    tick: npt.NDArray[np.int64],
    t_s: npt.NDArray[np.float64],
    values: npt.NDArray[np.float32],
    flags: npt.NDArray[np.uint32],
) -> Entries:
    """Raw samples seen as one-sample entries (min = max = the value)."""
    return Entries(
        tick_first=tick,
        tick_last=tick,
        t_first_s=t_s,
        t_last_s=t_s,
        flags=flags,
        order=np.zeros(len(tick), np.uint16),
        vmin=values,
        vmax=values,
    )


def compute_entries(
    first_tick: int,
    t_s: npt.NDArray[np.float64],
    analog: npt.NDArray[np.float32],
    flags: npt.NDArray[np.uint32],
    step_ticks: int = OVERVIEW_STEP_TICKS,
) -> Entries:
    """Overview entries of one contiguous chunk."""
    n = len(t_s)
    values = overview_values(analog)
    tick = np.arange(first_tick, first_tick + n, dtype=np.int64)
    group = tick // step_ticks
    starts = np.concatenate(([0], np.flatnonzero(np.diff(group)) + 1))
    lengths = np.diff(np.append(starts, n))
    offsets = np.arange(step_ticks)
    valid = offsets[None, :] < lengths[:, None]
    index = np.where(valid, starts[:, None] + offsets[None, :], 0)
    gathered = values[:, index]  # (F, E, step)
    usable = valid[None, :, :] & ~np.isnan(gathered)
    low = np.where(usable, gathered, np.float32(np.inf))
    high = np.where(usable, gathered, np.float32(-np.inf))
    arg_min = low.argmin(axis=2)
    arg_max = high.argmax(axis=2)
    vmin = np.take_along_axis(low, arg_min[:, :, None], axis=2)[:, :, 0]
    vmax = np.take_along_axis(high, arg_max[:, :, None], axis=2)[:, :, 0]
    empty = ~usable.any(axis=2)
    vmin[empty] = np.nan
    vmax[empty] = np.nan
    bits = (1 << np.arange(len(OVERVIEW_FIELDS), dtype=np.uint32))[:, None]
    order = ((arg_min < arg_max) * bits).sum(axis=0).astype(np.uint16)
    last = starts + lengths - 1
    return Entries(
        tick_first=tick[starts],
        tick_last=tick[last],
        t_first_s=t_s[starts],
        t_last_s=t_s[last],
        flags=np.bitwise_or.reduceat(flags, starts).astype(np.uint32),
        order=order,
        vmin=vmin.astype(np.float32),
        vmax=vmax.astype(np.float32),
    )


ENTRY_DTYPE = np.dtype(
    [
        ("tick_first", "<i8"),
        ("tick_last", "<i8"),
        ("t_first_s", "<f8"),
        ("t_last_s", "<f8"),
        ("flags", "<u4"),
        ("order", "<u2"),
        ("vmin", "<f4", (len(OVERVIEW_FIELDS),)),
        ("vmax", "<f4", (len(OVERVIEW_FIELDS),)),
    ]
)
"""One packed overview entry (118 bytes, no padding, little-endian).

Blobs are uncompressed records so that the overviews of a whole session are read with
one ``b"".join`` and one ``np.frombuffer``: zlib saved 25 % of a small table but made
a 2000-point plot of a 10-minute session 3x slower (15 ms instead of ~5 ms).
"""


def pack_entries(entries: Entries) -> bytes:
    """Serialise entries as :data:`ENTRY_DTYPE` records."""
    records = np.empty(len(entries), ENTRY_DTYPE)
    records["tick_first"] = entries.tick_first
    records["tick_last"] = entries.tick_last
    records["t_first_s"] = entries.t_first_s
    records["t_last_s"] = entries.t_last_s
    records["flags"] = entries.flags
    records["order"] = entries.order
    records["vmin"] = entries.vmin.T
    records["vmax"] = entries.vmax.T
    return records.tobytes()


def unpack_entries(blobs: list[bytes]) -> Entries:
    """Entries of several overview blobs, concatenated in the order given.

    Raises:
        ValueError: A blob is not a whole number of records.
    """
    for blob in blobs:
        if len(blob) % ENTRY_DTYPE.itemsize:
            raise ValueError(f"corrupt overview blob of {len(blob)} bytes")
    records = np.frombuffer(b"".join(blobs), ENTRY_DTYPE)
    return Entries(
        tick_first=records["tick_first"].astype(np.int64),
        tick_last=records["tick_last"].astype(np.int64),
        t_first_s=records["t_first_s"].astype(np.float64),
        t_last_s=records["t_last_s"].astype(np.float64),
        flags=records["flags"].astype(np.uint32),
        order=records["order"].astype(np.uint16),
        vmin=np.ascontiguousarray(records["vmin"].T, dtype=np.float32),
        vmax=np.ascontiguousarray(records["vmax"].T, dtype=np.float32),
    )


def reduce_entries(entries: Entries, keys: npt.NDArray[np.int64], n_buckets: int) -> dict[str, np.ndarray]:
    """Reduce entries to at most ``n_buckets`` buckets of two points each.

    Buckets split the key range ``[keys[0], keys[-1]]`` into ``n_buckets`` consecutive,
    near-equal ranges (edges ``floor(linspace(k0, k1 + 1, n_buckets + 1))``); buckets
    without entries (tick gaps) are left out. Each kept bucket gives two points:

    - ``tick`` / ``t_s``: first point at the bucket's first sample, second at its last;
    - each field of :data:`OVERVIEW_FIELDS`: the bucket's minimum and maximum, in the
      order they occurred (so a line through the points keeps every spike, drawn
      within its bucket);
    - ``flags``: the OR of the bucket's flags, on both points.

    Args:
        entries: Entries in tick order.
        keys: Bucketing key of each entry (tick for samples, tick group for overview).
        n_buckets: Largest number of buckets.

    Returns:
        Columns ``tick``, ``t_s``, ``flags`` and the overview fields, length ``2 * kept``.
    """
    n = len(entries)
    if n == 0:
        return _empty_columns()
    edges = np.unique(np.floor(np.linspace(keys[0], keys[-1] + 1, n_buckets + 1)).astype(np.int64))
    bucket = np.searchsorted(edges, keys, side="right") - 1
    starts = np.concatenate(([0], np.flatnonzero(np.diff(bucket)) + 1))
    ends = np.append(starts[1:], n) - 1
    of_entry = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, n)))
    mins = np.fmin.reduceat(entries.vmin, starts, axis=1)
    maxs = np.fmax.reduceat(entries.vmax, starts, axis=1)
    position = np.arange(n)
    min_at = np.minimum.reduceat(np.where(entries.vmin == mins[:, of_entry], position, n), starts, axis=1)
    max_at = np.minimum.reduceat(np.where(entries.vmax == maxs[:, of_entry], position, n), starts, axis=1)
    field_bit = np.arange(len(OVERVIEW_FIELDS))[:, None]
    own_order = (entries.order[np.minimum(min_at, n - 1)] >> field_bit) & 1
    min_first = (min_at < max_at) | ((min_at == max_at) & (own_order == 1))
    first = np.where(min_first, mins, maxs)
    second = np.where(min_first, maxs, mins)
    columns: dict[str, np.ndarray] = {
        "tick": _interleave(entries.tick_first[starts], entries.tick_last[ends]),
        "t_s": _interleave(entries.t_first_s[starts], entries.t_last_s[ends]),
    }
    for i, name in enumerate(OVERVIEW_FIELDS):
        columns[name] = _interleave(first[i].astype(np.float64), second[i].astype(np.float64))
    flags = np.bitwise_or.reduceat(entries.flags, starts).astype(np.int64)
    columns["flags"] = _interleave(flags, flags)
    return columns


def _interleave(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(2 * len(a), dtype=a.dtype)
    out[0::2] = a
    out[1::2] = b
    return out


def _empty_columns() -> dict[str, np.ndarray]:
    columns: dict[str, np.ndarray] = {"tick": np.zeros(0, np.int64), "t_s": np.zeros(0)}
    for name in OVERVIEW_FIELDS:
        columns[name] = np.zeros(0)
    columns["flags"] = np.zeros(0, np.int64)
    return columns
