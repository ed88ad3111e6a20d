"""How samples are packed into chunk rows (layout 1).

A chunk is a run of samples with contiguous tick numbers (a gap in the ticks, e.g. from
a queue overflow in the loop, always starts a new chunk), stored as one ``samples`` row:
``(session_id, chunk_index, first_tick, n, t0_s, t1_s, layout, data, stats...)``.
Ticks are not stored: they are ``first_tick + range(n)``, so a lost tick shows up as
``first_tick != previous first_tick + previous n`` and :func:`find_gaps` finds it from
the row headers alone.

``data`` (layout 1) is one byte of time mode followed by a zlib stream (level 1) of:

1. the nine analog fields (``q_des_rad`` ... ``tau_h_nm`` in :data:`ANALOG_FIELDS`
   order) as float32, column after column (column-major, ``9 * n`` values),
   byte-shuffled (all first bytes, then all second bytes...);
2. ``flags`` as uint32, byte-shuffled;
3. only when the time mode is not 0, ``n`` float64 values, byte-shuffled.

Time mode 0: ``t_s == tick * period_s`` for every sample (what the loop writes), nothing
stored. Mode 1: a float64 residual ``t_s - tick * period_s`` is stored and added back;
it is used only when that reconstruction is bit-exact. Mode 2: raw float64 ``t_s``. So
``t_s`` always comes back exactly.

Why this layout (figures from ``benchmarks/recorder.py`` data, 1000-sample chunks):

=================================  ==============  ======================
packing of the 10 stored columns   bytes / sample  pack time / sample
=================================  ==============  ======================
float32, no compression            40.0            0.08 us
float32, zlib level 1              25.6            1.1 us
float32, byte-shuffled, zlib 1     19.1            0.85 us (this layout)
float32, byte-shuffled, zlib 6     18.6            +40 % zlib time
float64, byte-shuffled, zlib 1     48.0            1.8 us
=================================  ==============  ======================

float32 keeps angles to ~1e-7 relative (0.1 urad at 1 rad, far below an encoder's
resolution); byte shuffling puts the slowly-varying sign/exponent bytes together,
which zlib then squeezes. With the row, index and overview overhead the file grows by
~22 B per sample, 1.3 MB per minute at 1 kHz (target < 3 MB). For comparison, one row
per tick (a WITHOUT ROWID table keyed by session and tick, 12 REAL/INTEGER columns,
measured the same way) takes 116 B per sample, 7 MB per minute, and a plot of a
session would have to read every row.

The summary statistics of each chunk (squared error sum, maximum errors and torque,
ticks in each gain limit) are computed from the float64 originals before packing and
stored as columns, so a session's summary is a SQL aggregate over its chunk rows.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from control_core.contract import ANALOG_FIELDS, EXERCISE_EXCLUDED, SAMPLE_FIELDS, SampleFlag, error_rad
from sessions.storage.overview import compute_entries, pack_entries

LAYOUT_VERSION = 1
"""Value of the ``layout`` column for chunks written by this module."""

"""The float fields are stored as float32: :data:`~control_core.contract.ANALOG_FIELDS`."""

ZLIB_LEVEL = 1

T_NOMINAL = 0
T_RESIDUAL = 1
T_RAW = 2

_TICK = 0
_T = 1
_FLAGS = 11
_Q_DES = SAMPLE_FIELDS.index("q_des_rad")
_Q = SAMPLE_FIELDS.index("q_rad")
_TAU = SAMPLE_FIELDS.index("tau_nm")

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ChunkStats:
    """Summary statistics of one chunk, from the float64 samples.

    Attributes:
        n: Number of samples (all of them).
        err_n: Exercise samples with a finite tracking error ``q_des_rad - q_rad``.
        err_sq_sum_rad2: Sum of the squared finite errors.
        max_abs_err_rad: Largest finite ``|q_des_rad - q_rad|`` (0 when none).
        max_abs_tau_nm: Largest finite ``|tau_nm|`` (0 when none).
        n_kp_limit: Samples with the KP_LIMIT flag bit set.
        n_ki_limit: Samples with the KI_LIMIT flag bit set.
        n_kd_limit: Samples with the KD_LIMIT flag bit set.
    """

    n: int
    err_n: int
    err_sq_sum_rad2: float
    max_abs_err_rad: float
    max_abs_tau_nm: float
    n_kp_limit: int
    n_ki_limit: int
    n_kd_limit: int


@dataclass(frozen=True, slots=True)
class PackedChunk:
    """One chunk ready for its ``samples`` row (and its ``sample_overview`` row).

    Attributes:
        first_tick: Tick of the first sample; the others follow one by one.
        n: Number of samples.
        t0_s: ``t_s`` of the first sample.
        t1_s: ``t_s`` of the last sample.
        data: The packed blob (see the module docstring).
        stats: Summary statistics of the chunk.
        overview_entries: Number of overview entries in ``overview``.
        overview: Packed overview blob (see :mod:`sessions.storage.overview`).
    """

    first_tick: int
    n: int
    t0_s: float
    t1_s: float
    data: bytes
    stats: ChunkStats
    overview_entries: int
    overview: bytes


@dataclass(frozen=True, slots=True)
class ChunkColumns:
    """The decoded columns of one chunk.

    Attributes:
        tick: int64 ticks.
        t_s: float64 session times.
        analog: float32 array of shape (9, n) in :data:`ANALOG_FIELDS` order.
        flags: uint32 flag bits.
    """

    tick: npt.NDArray[np.int64]
    t_s: FloatArray
    analog: npt.NDArray[np.float32]
    flags: npt.NDArray[np.uint32]

    def column(self, name: str) -> npt.NDArray[np.generic]:
        """One field by its :data:`SAMPLE_FIELDS` name."""
        if name == "tick":
            return self.tick
        if name == "t_s":
            return self.t_s
        if name == "flags":
            return self.flags
        row: npt.NDArray[np.float32] = self.analog[ANALOG_FIELDS.index(name)]
        return row


def samples_to_block(samples: Sequence[Sequence[float]]) -> FloatArray:
    """Stack sample tuples into an (n, 12) float64 array (ticks and flags exact).

    Raises:
        ValueError: A sample does not have the 12 fields of ``SAMPLE_FIELDS``.
    """
    block = np.array(samples, dtype=np.float64)
    if block.ndim != 2 or block.shape[1] != len(SAMPLE_FIELDS):
        raise ValueError(f"samples must have {len(SAMPLE_FIELDS)} fields, got shape {block.shape}")
    return block


def split_runs(block: FloatArray) -> list[FloatArray]:
    """Split a block where the ticks are not contiguous (each run becomes a chunk)."""
    if len(block) == 0:
        return []
    breaks = np.flatnonzero(np.diff(block[:, _TICK]) != 1.0) + 1
    return [run for run in np.split(block, breaks) if len(run)]


def chunk_stats(block: FloatArray) -> ChunkStats:
    """Summary statistics of a run of samples (float64, before packing).

    Only the exercise counts: samples flagged ``WIND_DOWN`` or ``SAFE_STOP``
    (:data:`~control_core.contract.EXERCISE_EXCLUDED`) are left out of every statistic
    but ``n``; they stay in the recording.
    """
    all_flags = block[:, _FLAGS].astype(np.int64)
    exercise = (all_flags & int(EXERCISE_EXCLUDED)) == 0
    err = error_rad(block[exercise, _Q_DES], block[exercise, _Q])
    err = np.abs(err[np.isfinite(err)])
    tau = np.abs(block[exercise, _TAU])
    tau = tau[np.isfinite(tau)]
    flags = all_flags[exercise]
    return ChunkStats(
        n=len(block),
        err_n=len(err),
        err_sq_sum_rad2=float(np.dot(err, err)),
        max_abs_err_rad=float(err.max()) if len(err) else 0.0,
        max_abs_tau_nm=float(tau.max()) if len(tau) else 0.0,
        n_kp_limit=int(np.count_nonzero(flags & SampleFlag.KP_LIMIT)),
        n_ki_limit=int(np.count_nonzero(flags & SampleFlag.KI_LIMIT)),
        n_kd_limit=int(np.count_nonzero(flags & SampleFlag.KD_LIMIT)),
    )


def _shuffle(values: npt.NDArray[np.generic]) -> bytes:
    flat = np.ascontiguousarray(values).reshape(-1)
    return flat.view(np.uint8).reshape(flat.size, flat.itemsize).T.tobytes()


def _unshuffle(buf: bytes, offset: int, dtype: type[np.generic], count: int) -> np.ndarray:
    itemsize = np.dtype(dtype).itemsize
    planes = np.frombuffer(buf, np.uint8, count * itemsize, offset).reshape(itemsize, count)
    return np.ascontiguousarray(planes.T).view(dtype).reshape(count)


def nominal_times(tick: npt.NDArray[np.int64], period_s: float) -> FloatArray:
    """``tick * period_s`` in float64, exactly as the packer computes it."""
    return tick.astype(np.float64) * period_s


def pack_run(run: FloatArray, period_s: float) -> tuple[bytes, npt.NDArray[np.float32], FloatArray]:
    """Pack one contiguous run (rows of ``samples_to_block``).

    Returns:
        The data blob, the float32 analog block (9, n) as stored, and the exact t_s.
    """
    n = len(run)
    tick = run[:, _TICK].astype(np.int64)
    t_s = np.ascontiguousarray(run[:, _T])
    analog = np.ascontiguousarray(run[:, 2:11].T, dtype=np.float32)
    flags = run[:, _FLAGS]
    if n and (flags.min() < 0 or flags.max() > 0xFFFFFFFF):
        raise ValueError("flags must fit in 32 bits")
    parts = [_shuffle(analog), _shuffle(flags.astype(np.uint32))]
    nominal = nominal_times(tick, period_s)
    if np.array_equal(nominal, t_s):
        mode = T_NOMINAL
    else:
        residual = t_s - nominal
        if np.array_equal(nominal + residual, t_s):
            mode = T_RESIDUAL
            parts.append(_shuffle(residual))
        else:
            mode = T_RAW
            parts.append(_shuffle(t_s))
    blob = bytes([mode]) + zlib.compress(b"".join(parts), ZLIB_LEVEL)
    return blob, analog, t_s


def pack_chunk(run: FloatArray, period_s: float) -> PackedChunk:
    """Pack one contiguous run of samples with its statistics and overview.

    Args:
        run: Rows of :func:`samples_to_block` with contiguous ticks (see
            :func:`split_runs`).
        period_s: Loop period of the session (for the time reconstruction).
    """
    data, analog, t_s = pack_run(run, period_s)
    first_tick = int(run[0, _TICK])
    flags = run[:, _FLAGS].astype(np.uint32)
    entries = compute_entries(first_tick, t_s, analog, flags)
    return PackedChunk(
        first_tick=first_tick,
        n=len(run),
        t0_s=float(t_s[0]),
        t1_s=float(t_s[-1]),
        data=data,
        stats=chunk_stats(run),
        overview_entries=len(entries),
        overview=pack_entries(entries),
    )


def unpack_chunk(data: bytes, first_tick: int, n: int, period_s: float) -> ChunkColumns:
    """Decode a layout-1 blob back into columns.

    Raises:
        ValueError: The blob is not a layout-1 chunk of ``n`` samples.
    """
    mode = data[0]
    raw = zlib.decompress(data[1:])
    n_analog = len(ANALOG_FIELDS)
    expected = n * (4 * n_analog + 4 + (8 if mode != T_NOMINAL else 0))
    if len(raw) != expected or mode not in (T_NOMINAL, T_RESIDUAL, T_RAW):
        raise ValueError(f"corrupt chunk: {len(raw)} bytes for {n} samples (mode {mode})")
    analog = _unshuffle(raw, 0, np.float32, n_analog * n).reshape(n_analog, n)
    flags = _unshuffle(raw, 4 * n_analog * n, np.uint32, n)
    tick = np.arange(first_tick, first_tick + n, dtype=np.int64)
    if mode == T_NOMINAL:
        t_s = nominal_times(tick, period_s)
    else:
        stored = _unshuffle(raw, (4 * n_analog + 4) * n, np.float64, n)
        t_s = nominal_times(tick, period_s) + stored if mode == T_RESIDUAL else stored
    return ChunkColumns(tick=tick, t_s=t_s, analog=analog, flags=flags)


@dataclass(frozen=True, slots=True)
class ChunkHeader:
    """The row header of a chunk (no blob), enough to check contiguity."""

    chunk_index: int
    first_tick: int
    n: int


def find_gaps(headers: Sequence[ChunkHeader]) -> list[tuple[int, int]]:
    """Missing tick ranges between consecutive chunks.

    Returns:
        ``(first_missing_tick, n_missing)`` per gap; a repeated or backwards tick counts
        as a gap of ``n_missing <= 0``.
    """
    gaps: list[tuple[int, int]] = []
    for prev, cur in itertools.pairwise(headers):
        expected = prev.first_tick + prev.n
        if cur.first_tick != expected:
            gaps.append((expected, cur.first_tick - expected))
    return gaps


def rmse(err_sq_sum_rad2: float, err_n: int) -> float:
    """Root mean square from a sum of squares (NaN when there are no samples)."""
    return math.sqrt(err_sq_sum_rad2 / err_n) if err_n else math.nan
