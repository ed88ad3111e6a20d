"""Identification from a recorded tracking session alone, and sample rows of a simulation.

In a tracking session the torque written to the actuator is recorded at every tick and
the wearer is relaxed, so eq. 1 is fixed with its scale: ``scale_source`` is
"tracking session".
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy.typing as npt

from control_core.contract import SAMPLE_FIELDS
from control_core.identification.errors import Cancelled, IdentificationError
from control_core.identification.fit import DEFAULT_OPTIONS, identify_segments
from control_core.identification.options import IdentificationOptions
from control_core.identification.result import IdentificationResult
from control_core.pendulum.recorded import columns_from_rows, segment_from_columns
from control_core.simulate import SimulationResult


def rows_from_simulation(result: SimulationResult) -> list[tuple[Any, ...]]:
    """Sample tuples of a closed-loop simulation, as the loop records them.

    ``simulate`` already writes the contract's sample row (measured angle and velocity,
    flags); only the tick and the flags become integers.
    """
    s = result.series
    cols: list[list[Any]] = [s[name].tolist() for name in SAMPLE_FIELDS]
    cols[0] = [int(v) for v in cols[0]]
    cols[-1] = [int(v) for v in cols[-1]]
    return list(zip(*cols, strict=True))


MAX_DELAY_TICKS = 10
"""Longest delay between a written torque and its acting that a fit told none looks for (10 ms
at 1 kHz; an AK motor on a loaded bus answers within 1-2)."""
DELAY_SEARCH_PATIENCE = 2
"""The search stops after this many delays in a row fit worse than the best one (the error
grows on either side of the true delay): a leg without delay costs 3 fits, not 11."""


def identify_tracking(
    samples: Mapping[str, npt.ArrayLike] | Sequence[Sequence[Any]],
    *,
    actuator_delay_ticks: int | None = 0,
    options: IdentificationOptions = DEFAULT_OPTIONS,
    cancelled: Cancelled | None = None,
) -> IdentificationResult:
    """Fit eq. 1 to a recorded tracking session alone (torque known, wearer relaxed).

    Args:
        samples: Sample columns by ``SAMPLE_FIELDS`` name, or sample tuples.
        actuator_delay_ticks: Ticks between writing a torque and its acting; None: not
            known, estimated. Delays from 0 up to :data:`MAX_DELAY_TICKS` are fitted (until
            :data:`DELAY_SEARCH_PATIENCE` in a row fit worse than the best) and the one
            whose model follows the recorded angle best (least RMS error) is kept; the
            result says which (``actuator_delay_ticks``, ``delay_estimated``). Told
            nothing, a fit assuming none on a leg driven 1-2 ms late had q_r 0.02-0.04 rad off.
        options: Checks, filter and fit settings.
        cancelled: Asked during the fits; True stops them (:class:`IdentificationCancelledError`).

    Raises:
        IdentificationError: The data cannot be identified at any delay tried (the first
            delay's reason).
    """
    columns = samples if isinstance(samples, Mapping) else columns_from_rows(samples)
    if actuator_delay_ticks is not None:
        fit = _fit(columns, actuator_delay_ticks, options, cancelled)
        return replace(fit, actuator_delay_ticks=actuator_delay_ticks)
    began = time.perf_counter()
    best: IdentificationResult | None = None
    refusal: IdentificationError | None = None
    worse = 0  # delays fitted in a row since the best, each following the angle less well
    for delay in range(MAX_DELAY_TICKS + 1):
        try:
            result = _fit(columns, delay, options, cancelled)
        except IdentificationError as exc:
            refusal = refusal or exc
            continue
        if best is None or result.rms_error_rad < best.rms_error_rad:
            best, worse = replace(result, actuator_delay_ticks=delay, delay_estimated=True), 0
        else:
            worse += 1
            if worse == DELAY_SEARCH_PATIENCE:
                break  # the error grows away from the best delay: no need to fit the rest
    if best is None:
        assert refusal is not None
        raise refusal
    return replace(best, fit_time_s=time.perf_counter() - began)


def _fit(
    columns: Mapping[str, npt.ArrayLike],
    delay_ticks: int,
    options: IdentificationOptions,
    cancelled: Cancelled | None = None,
) -> IdentificationResult:
    segment = segment_from_columns(columns, "tracking", actuator_delay_ticks=delay_ticks)
    return identify_segments([], [segment], "tracking session", options=options, cancelled=cancelled)
