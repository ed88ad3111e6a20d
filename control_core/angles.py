"""Angles as people read them: the plant's radians in degrees, and the knee's angle as flexion.

The plant's angle ``q`` is negative in flexion (the contract's convention); records,
progress, reports, the PDF and the planner's refusals show flexion in degrees, positive.
One conversion for every Python surface (the page has its own, in ``web/util.js``).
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


def angle_words(q_rad: float | None) -> str:
    """``"46° flexion"``, ``"3° hyperextension"`` or ``"0° (full extension)"``."""
    if q_rad is None or not math.isfinite(q_rad):
        return "—"
    deg = flexion_deg(q_rad)
    if abs(deg) < 0.5:
        return "0° (full extension)"
    return f"{deg:.0f}° flexion" if deg > 0 else f"{-deg:.0f}° hyperextension"


def angle_text(q_rad: float) -> str:
    """An angle a clinician reads, with the value a script sends: ``"10° flexion (-0.175 rad)"``."""
    return f"{angle_words(q_rad)} ({q_rad:.3f} rad)"
