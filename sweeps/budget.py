"""Memory a sweep needs, estimated before it runs, and the refusal when it does not fit."""

from __future__ import annotations

import os
from dataclasses import dataclass

from control_core.validation import ParameterError
from sweeps.chunk import TEST_METRICS, TRIP_METRICS
from sweeps.config import SweepConfig

GIB = 1024**3
USABLE_FRACTION = 0.8
"""Share of the available memory a sweep may plan to use."""
CONCURRENT_CHUNKS = 2
"""Chunks assumed in memory at once (two workers of a 2-core machine)."""


@dataclass(frozen=True, slots=True)
class MemoryEstimate:
    """Bytes of the largest chunk's batch, of the dataset and of the design."""

    chunk_bytes: int
    dataset_bytes: int
    design_bytes: int

    @property
    def total_bytes(self) -> int:
        """What the sweep needs at its peak."""
        return CONCURRENT_CHUNKS * self.chunk_bytes + self.dataset_bytes + self.design_bytes


def estimate(config: SweepConfig) -> MemoryEstimate:
    """Estimate a sweep's memory from its sizes (the simulator's random inputs dominate a chunk)."""
    steps = max(round(config.durations_s[t] / 0.001) + 1 for t in config.tests)
    pops, laws = len(config.populations), len(config.laws)
    rows_per_batch = config.chunk_size * pops * laws * (2 if "disturbance" in config.tests else 1)
    # Per noise group and tick: two float64 noise streams and one stale flag; per row ~2 KB of packed arrays.
    chunk = config.chunk_size * pops * steps * 17 + rows_per_batch * 2048
    n_columns = 4 + len(config.populations[0].distributions)
    n_columns += sum(len(TEST_METRICS[t]) + len(TRIP_METRICS) for t in config.tests)
    # The table is held as read, as numpy columns and once more by the analysis.
    dataset = 3 * config.cases * pops * laws * n_columns * 8
    design = config.cases * max(1, len(config.factors)) * 8 if config.sensitivity else 0
    return MemoryEstimate(chunk, dataset, design)


def available_bytes() -> int:
    """Memory available to new work (``MemAvailable``; physical memory where it is unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def check_memory(config: SweepConfig, available: int | None = None) -> MemoryEstimate:
    """Refuse a sweep whose estimate exceeds the usable share of available memory.

    Raises:
        ParameterError: On ``sweep.cases`` (or ``sweep.chunk_size`` when one chunk alone
            does not fit), with both figures.
    """
    est = estimate(config)
    avail = available_bytes() if available is None else available
    usable = USABLE_FRACTION * avail
    if est.total_bytes > usable:
        field = "sweep.chunk_size" if CONCURRENT_CHUNKS * est.chunk_bytes > usable else "sweep.cases"
        raise ParameterError(
            field,
            f"the sweep needs about {est.total_bytes / GIB:.1f} GiB ({est.dataset_bytes / GIB:.1f} GiB of results, "
            f"{CONCURRENT_CHUNKS} x {est.chunk_bytes / GIB:.2f} GiB per chunk), more than the "
            f"{usable / GIB:.1f} GiB usable of {avail / GIB:.1f} GiB available; run fewer cases or smaller chunks",
        )
    return est
