"""The live snapshot both runners publish: loop state, the latest sample, its error.

``exercise_end_t_s`` is the session time the exercise ended at (the first stop, wind-down,
safety trip or e-stop event): after it the leg is being brought to rest, and what the
exercise did (its repetitions, its time) is counted up to it, not to the latest sample.
"""

from __future__ import annotations

from typing import Any

from control_core.contract import FIELD_INDEX, EventKind, Sample, error_rad, sample_dict

_Q_DES = FIELD_INDEX["q_des_rad"]
_Q = FIELD_INDEX["q_rad"]


ENDING_EVENTS = frozenset({EventKind.STOP, EventKind.WIND_DOWN, EventKind.SAFETY_TRIP, EventKind.ESTOP})
"""The events that end the exercise (the first one's time is ``exercise_end_t_s``)."""


def snapshot_dict(
    state: str,
    status: str,
    reason: str,
    sample: Sample | None,
    dropped_samples: int,
    exercise_end_t_s: float | None = None,
) -> dict[str, Any]:
    """The snapshot: ``state``, ``status``, ``reason``, ``exercise_end_t_s``; once a tick ran, its sample and error."""
    snap: dict[str, Any] = {"state": state, "status": status, "reason": reason, "exercise_end_t_s": exercise_end_t_s}
    if sample is None:
        return snap
    snap.update(sample_dict(sample))
    snap["error_rad"] = error_rad(sample[_Q_DES], sample[_Q])
    snap["safety_reason"] = reason
    snap["dropped_samples"] = dropped_samples
    return snap
