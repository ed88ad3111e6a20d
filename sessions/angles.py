"""Angles as people read them: the plant's radians in degrees, and the knee's angle as flexion.

The plant's angle ``q`` is negative in flexion (the contract's convention); records,
progress, reports and the PDF show flexion in degrees, positive. One conversion for
every Python surface (the page has its own, in ``web/util.js``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


def flexion_deg(q_rad: float) -> float:
    """Knee flexion in degrees of the plant's angle ``q_rad``."""
    return -math.degrees(q_rad)


def flexion_deg_series(q_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Knee flexion in degrees of a series of the plant's angles."""
    flexion: npt.NDArray[np.float64] = -np.degrees(np.asarray(q_rad, dtype=np.float64))
    return flexion


def deg_or_none(value: object) -> float | None:
    """``value`` (radians) in degrees, or None when it is not a finite number."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return math.degrees(value)
    return None
