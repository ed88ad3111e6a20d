"""Identification from a recorded tracking session alone, and sample rows of a simulation.

In a tracking session the torque written to the actuator is recorded at every tick and
the wearer is relaxed, so eq. 1 is fixed with its scale: ``scale_source`` is
"tracking session".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy.typing as npt

from control_core.contract import SAMPLE_FIELDS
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


def identify_tracking(
    samples: Mapping[str, npt.ArrayLike] | Sequence[Sequence[Any]],
    *,
    actuator_delay_ticks: int = 0,
    options: IdentificationOptions = DEFAULT_OPTIONS,
) -> IdentificationResult:
    """Fit eq. 1 to a recorded tracking session alone (torque known, wearer relaxed).

    Args:
        samples: Sample columns by ``SAMPLE_FIELDS`` name, or sample tuples.
        actuator_delay_ticks: Ticks between writing a torque and its acting.
        options: Checks, filter and fit settings.
    """
    columns = samples if isinstance(samples, Mapping) else columns_from_rows(samples)
    segment = segment_from_columns(columns, "tracking", actuator_delay_ticks=actuator_delay_ticks)
    return identify_segments([], [segment], "tracking session", options=options)
