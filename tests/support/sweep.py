"""Helpers shared by the sweep tests."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

SMALL = """
[sweep]
cases = 6
seed = 11
chunk_size = 2
tracking_duration_s = 1.0
safety_duration_s = 3.0
disturbance_duration_s = 3.5

[subjects.A]
around = "A"
spread = 0.2

[subjects.B]
around = "B"
spread = 0.2

[supervisor]
tracking_error_limit_rad = 1.5

[parameters.nonideal]
actuator_delay_s = { dist = "uniform", min = 0.0, max = 0.003 }
backlash_rad = { dist = "uniform", min = 0.0, max = 0.004 }
can_drop_probability = 0.02
random_bursts_per_s = 0.5
"""
"""A small sweep: six cases around A and B, short runs, some non-idealities."""


def assert_same_rows(a: pa.Table, b: pa.Table) -> None:
    """Same columns, same values in the same order (NaN equal to NaN: 'does not apply')."""
    assert a.column_names == b.column_names
    assert a.num_rows == b.num_rows
    for name in a.column_names:
        x = a.column(name).to_numpy(zero_copy_only=False)
        y = b.column(name).to_numpy(zero_copy_only=False)
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name
