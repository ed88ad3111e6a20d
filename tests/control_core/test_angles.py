"""One conversion of angles for every Python surface: flexion is the plant's angle, negated, in degrees."""

from __future__ import annotations

import math

import numpy as np

from control_core.angles import angle_words, deg_or_none, flexion_deg, flexion_deg_series
from sessions.wording import span_deg


def test_flexion_is_the_negated_angle_in_degrees_for_numbers_and_series() -> None:
    assert flexion_deg(-math.pi / 2) == 90.0
    assert flexion_deg(0.1) < 0  # hyperextension
    assert np.allclose(flexion_deg_series([-math.pi / 2, 0.0, math.pi / 4]), [90.0, 0.0, -45.0])
    assert angle_words(-math.pi / 2) == "90° flexion"


def test_degrees_only_of_finite_numbers() -> None:
    assert deg_or_none(math.pi) == 180.0
    assert deg_or_none(1) == math.degrees(1)
    for value in (None, math.nan, math.inf, "1.0", True):
        assert deg_or_none(value) is None
    assert span_deg(math.nan) == "—"
    assert span_deg(math.pi / 18) == "10.0°"
