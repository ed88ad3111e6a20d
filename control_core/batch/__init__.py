"""Vectorised batch simulator: many closed-loop cases at once, cross-checked against the scalar one.

The core is pure computation (numpy, optionally numba), no I/O. See
:func:`~control_core.batch.simulate.simulate_batch`.
"""

from control_core.batch.codes import REASON_NAMES
from control_core.batch.result import METRIC_NAMES, SERIES_NAMES, BatchResult
from control_core.batch.simulate import numba_available, resolve_backend, simulate_batch, steps_for
from control_core.batch.spec import IDEAL, NONIDEALITY_FIELDS, BatchCase, NonIdealities

__all__ = [
    "IDEAL",
    "METRIC_NAMES",
    "NONIDEALITY_FIELDS",
    "REASON_NAMES",
    "SERIES_NAMES",
    "BatchCase",
    "BatchResult",
    "NonIdealities",
    "numba_available",
    "resolve_backend",
    "simulate_batch",
    "steps_for",
]
