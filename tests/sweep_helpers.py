"""Helpers shared by the sweep tests."""

from __future__ import annotations

import numpy as np
import pyarrow as pa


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
