"""Codes shared by the batch kernels and their readers: safe-stop reasons and flag bits."""

from __future__ import annotations

REASON_NONE = 0
REASON_STALE_FEEDBACK = 1
REASON_NON_FINITE_FEEDBACK = 2
REASON_NON_FINITE_CONTROL = 3
REASON_RANGE_OF_MOTION = 4
REASON_VELOCITY = 5
REASON_TRACKING_ERROR = 6

REASON_NAMES: dict[int, str] = {
    REASON_NONE: "none",
    REASON_STALE_FEEDBACK: "stale_feedback",
    REASON_NON_FINITE_FEEDBACK: "non_finite_feedback",
    REASON_NON_FINITE_CONTROL: "non_finite_controller",
    REASON_RANGE_OF_MOTION: "range_of_motion",
    REASON_VELOCITY: "velocity",
    REASON_TRACKING_ERROR: "tracking_error",
}
"""Reason code -> name, in the supervisor's order of checks (the first failing one wins)."""
