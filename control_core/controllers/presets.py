"""Named parameter sets for the four laws.

``paper``: the values of the paper's experiments (Kp 300, Ki 2, Kd 7, lambda 30,
H 0.5), F = 18 N m (the actuator limit). In SI units with errors in rad, lambda = 30
barely moves the gains (Kp changes by well under 1 in a minute): the paper's Fig. 6
shows visible variation, so its units or scaling differ from ours. Use this preset to
compare with the paper's numbers, not to see adaptation.

``default``: the same initial gains, H and F, with adaptation rates chosen so the
adaptation is visible within a few seconds of a 0.6 rad, 1 Hz sine (Kp rises by tens
to about a hundred N m/rad), and gain limits that keep APID's Kp from running away.
This is what a session uses unless told otherwise.
"""

from __future__ import annotations

import enum
from dataclasses import replace

from control_core.controllers.gains import GainLimits
from control_core.controllers.types import CONTROLLER_KINDS, AdaptationRates, ControllerParams
from control_core.validation import ParameterError

PAPER_ADAPTATION = AdaptationRates(kp=30.0, ki=30.0, kd=30.0)
DEFAULT_ADAPTATION = AdaptationRates(kp=20000.0, ki=2000.0, kd=200.0)
PAPER_GAIN_LIMITS = GainLimits(
    kp_min=0.0,
    kp_max=5000.0,
    ki_min=0.0,
    ki_max=1000.0,
    kd_min=0.0,
    kd_max=200.0,
    kp_rate_max_per_s=1e4,
    ki_rate_max_per_s=1e4,
    kd_rate_max_per_s=1e4,
)
DEFAULT_GAIN_LIMITS = GainLimits()

PAPER_PRESET = ControllerParams(
    kind="apsmc",
    kp=300.0,
    ki=2.0,
    kd=7.0,
    h_s=0.5,
    force_limit_nm=18.0,
    adaptation=PAPER_ADAPTATION,
    gain_limits=PAPER_GAIN_LIMITS,
)


class ControllerPreset(enum.StrEnum):
    """Names of the parameter sets."""

    DEFAULT = "default"
    PAPER = "paper"


CONTROLLER_PRESETS: dict[str, ControllerParams] = {
    ControllerPreset.PAPER: PAPER_PRESET,
    ControllerPreset.DEFAULT: replace(PAPER_PRESET, adaptation=DEFAULT_ADAPTATION, gain_limits=DEFAULT_GAIN_LIMITS),
}


def controller_preset(kind: str, preset: str = "default") -> ControllerParams:
    """The preset ``preset`` ("paper" or "default") for the law ``kind``.

    Fixed-gain laws (pid, psmc) keep the adaptation rates in their parameters but never
    use them.
    """
    if kind not in CONTROLLER_KINDS:
        raise ParameterError("kind", f"unknown controller {kind!r}; known: {', '.join(CONTROLLER_KINDS)}")
    try:
        base = CONTROLLER_PRESETS[preset]
    except KeyError:
        raise ParameterError("preset", f"unknown preset {preset!r}; known: paper, default") from None
    return replace(base, kind=kind)
