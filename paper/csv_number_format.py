"""How each value of the reproduction's CSV files is written: shared by the Python and the compiled formatter."""

PRECISION = 10
"""Significant digits of every value (``%.10g``)."""

TIE_MARGIN = 1e-5
"""Distance from .5 below which the scaled value's rounding is left to Python (about 5 ulp at 1e10)."""

MAX_CHARS = 18
"""Longest text of one value plus its separator: ``-1.234567891e-100,``."""
