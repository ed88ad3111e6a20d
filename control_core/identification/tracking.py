"""Identification from a recorded tracking session alone, and sample rows of a simulation.

In a tracking session the torque written to the actuator is recorded at every tick and
the wearer is relaxed, so eq. 1 is fixed with its scale: ``scale_source`` is
"tracking session".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from control_core.identification.fit import DEFAULT_OPTIONS, identify_segments
from control_core.identification.options import IdentificationOptions
from control_core.identification.result import IdentificationResult
from control_core.pendulum.recorded import columns_from_rows, segment_from_columns
from control_core.runtime.telemetry import SampleFlag
from control_core.simulate import SimulationResult


def rows_from_simulation(result: SimulationResult) -> list[tuple[Any, ...]]:
    """Sample tuples (``SAMPLE_FIELDS`` order) of a batch simulation, as the loop records them.

    The measured angle and velocity are the encoder's; saturated ticks carry
    ``TORQUE_SATURATED``; gain-limit bits are kept.
    """
    s = result.series
    n = len(s["t_s"])
    flags = (s["limit_bits"].astype(np.int64) & ~1) | np.where(s["saturated"] > 0, int(SampleFlag.TORQUE_SATURATED), 0)
    cols: list[list[Any]] = [list(range(n))]
    cols += [s[name].tolist() for name in ("t_s", "q_des_rad", "q_meas_rad", "qd_rad_s", "tau_nm", "proxy_rad")]
    cols += [s[name].tolist() for name in ("kp", "ki", "kd", "tau_h_nm")]
    cols.append(flags.tolist())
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
