"""Entry point of the batch simulator: many closed-loop cases stepped together.

:func:`simulate_batch` packs the cases into arrays (:mod:`control_core.batch.inputs`)
and runs a kernel: the compiled one (:mod:`control_core.batch.nb_kernel`, numba, one
tight loop per case, both cores) when numba is installed, else the numpy one
(:mod:`control_core.batch.np_kernel`, a loop over ticks with numpy over cases). Both
follow the scalar step functions equation for equation and are held to
:func:`control_core.simulate.simulate` by the tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from control_core.batch import np_kernel
from control_core.batch.inputs import pack
from control_core.batch.result import BatchResult, finish_metrics, series_of
from control_core.batch.spec import BatchCase
from control_core.contract import PERIOD_S
from control_core.validation import ParameterError, require_positive

BACKENDS: tuple[str, ...] = ("auto", "numba", "numpy")


def numba_available() -> bool:
    """Whether the compiled kernel can be used (numba importable)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_backend(backend: str) -> str:
    """``auto`` -> ``numba`` when available, else ``numpy``; refuses unknown names."""
    if backend not in BACKENDS:
        raise ParameterError("backend", f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if backend == "auto":
        return "numba" if numba_available() else "numpy"
    if backend == "numba" and not numba_available():
        raise ParameterError("backend", "numba is not installed (pip install numba, or use backend='numpy')")
    return backend


def steps_for(duration_s: float, dt_s: float) -> int:
    """Ticks of a run of ``duration_s`` (both ends included), as the scalar simulator counts them."""
    return round(duration_s / dt_s) + 1


def simulate_batch(
    cases: Sequence[BatchCase],
    *,
    duration_s: float,
    dt_s: float = PERIOD_S,
    substeps: int = 4,
    record: Sequence[int] = (),
    seed: int = 0,
    backend: str = "auto",
) -> BatchResult:
    """Run every case for ``duration_s`` and return their metrics (and chosen series).

    Args:
        cases: The runs; all share the duration, period and sub-steps.
        duration_s: Simulated time of each run.
        dt_s: Control period.
        substeps: Plant sub-steps per period.
        record: Indices of the cases whose full series are returned.
        seed: Seed of the random inputs (noise, CAN faults, random bursts); a case's
            draws depend on the seed and its noise group only.
        backend: ``auto``, ``numba`` or ``numpy``.

    Returns:
        The metrics of every case, the recorded series and the backend used.
    """
    if not cases:
        raise ParameterError("cases", "a batch needs at least one case")
    require_positive("duration_s", duration_s)
    require_positive("dt_s", dt_s)
    if not isinstance(substeps, int) or substeps < 1:
        raise ParameterError("substeps", f"must be a positive integer, got {substeps!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ParameterError("seed", f"must be a non-negative integer, got {seed!r}")
    chosen = resolve_backend(backend)
    n_steps = steps_for(duration_s, dt_s)
    rec = np.asarray(list(record), dtype=np.int64)
    if rec.size and (rec.min() < 0 or rec.max() >= len(cases)):
        raise ParameterError("record", f"case indices must be within 0..{len(cases) - 1}")
    pk = pack(cases, dt_s=dt_s, n_steps=n_steps, substeps=substeps, seed=seed)
    if chosen == "numba":
        from control_core.batch import nb_kernel

        acc, series = nb_kernel.run(pk, n_steps, dt_s, substeps, rec)
    else:
        acc, series = np_kernel.run(pk, n_steps, dt_s, substeps, rec)
    metrics = finish_metrics(acc, pk.metric, dt_s)
    recorded = {int(i): series_of(series[:, j]) for j, i in enumerate(rec)}
    return BatchResult(metrics=metrics, series=recorded, dt_s=dt_s, n_steps=n_steps, backend=chosen)


def steps_per_second(n_cases: int, duration_s: float, dt_s: float, elapsed_s: float) -> float:
    """Closed-loop ticks simulated per wall-clock second."""
    return n_cases * steps_for(duration_s, dt_s) / elapsed_s if elapsed_s > 0 else math.inf
