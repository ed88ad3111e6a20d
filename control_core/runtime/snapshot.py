"""The live snapshot both runners publish: loop state, the latest sample, its error."""

from __future__ import annotations

from typing import Any

from control_core.contract import FIELD_INDEX, Sample, error_rad, sample_dict

_Q_DES = FIELD_INDEX["q_des_rad"]
_Q = FIELD_INDEX["q_rad"]


def snapshot_dict(state: str, status: str, reason: str, sample: Sample | None, dropped_samples: int) -> dict[str, Any]:
    """The snapshot: ``state``, ``status``, ``reason`` and, once a tick ran, its sample and error."""
    snap: dict[str, Any] = {"state": state, "status": status, "reason": reason}
    if sample is None:
        return snap
    snap.update(sample_dict(sample))
    snap["error_rad"] = error_rad(sample[_Q_DES], sample[_Q])
    snap["safety_reason"] = reason
    snap["dropped_samples"] = dropped_samples
    return snap
