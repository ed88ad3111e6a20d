"""The compiled CSV formatter writes exactly what Python's ``%.10g`` writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paper.csv_text import format_rows, format_rows_python

pytest.importorskip("numba")


def _table() -> np.ndarray:
    rng = np.random.default_rng(7)
    scaled = rng.standard_normal((400, 6)) * 10.0 ** rng.integers(-40, 40, (400, 6))
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 1e-4, 9.999999999e-5, 9999999999.0, 99999999995.0, 1e22, 5e-324]
    ties = [1234567890.5, 1234567891.5, 0.5, 2.5, 1e-300, 1.5e300]  # exact ties and scales beyond 1e22: Python's rows
    rows = [rng.standard_normal((400, 6)), scaled, np.round(rng.standard_normal((400, 6)) * 1e3, 3)]
    rows.append(np.arange(2400.0).reshape(400, 6))
    rows.append(np.resize(np.array(special + ties), (3, 6)))
    return np.vstack(rows)


def test_compiled_rows_equal_python_percent_g() -> None:
    table = _table()
    assert format_rows(table) == format_rows_python(table)


def test_python_rows_are_spliced_in_place() -> None:
    table = np.array([[1.0, 2.0], [1234567890.5, 3.0], [4.0, 5.0]])
    assert format_rows(table) == b"1,2\n1234567890,3\n4,5\n"


def test_same_bytes_as_savetxt(tmp_path: Path) -> None:
    table = _table()
    path = tmp_path / "t.csv"
    np.savetxt(path, table, delimiter=",", fmt="%.10g")
    assert path.read_bytes() == format_rows(table)
