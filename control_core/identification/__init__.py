"""Identification of the shank's dynamics (eq. 1) from pendulum tests or tracking sessions.

Needs scipy (the ``identify`` extra). Entry points: :func:`identify_pendulum`,
:func:`identify_tracking`, :func:`identify_segments`; results are
:class:`IdentificationResult`; bad data raise :class:`IdentificationError`.

The names are loaded on first use: a server or a control process that only imports
:class:`IdentificationError` (or nothing) does not pay for scipy.signal and
scipy.optimize at start (0.8 s of every server start).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from control_core.identification.errors import IdentificationError
    from control_core.identification.fit import check_pendulum, identify_pendulum, identify_segments
    from control_core.identification.model import PARAM_NAMES, REFLEX_NAMES, simulate_angles
    from control_core.identification.options import IdentificationOptions
    from control_core.identification.result import SCALE_SOURCES, IdentificationResult
    from control_core.identification.tracking import identify_tracking, rows_from_simulation

_WHERE = {
    "IdentificationError": "errors",
    "check_pendulum": "fit",
    "identify_pendulum": "fit",
    "identify_segments": "fit",
    "PARAM_NAMES": "model",
    "REFLEX_NAMES": "model",
    "simulate_angles": "model",
    "IdentificationOptions": "options",
    "SCALE_SOURCES": "result",
    "IdentificationResult": "result",
    "identify_tracking": "tracking",
    "rows_from_simulation": "tracking",
}

__all__ = [
    "PARAM_NAMES",
    "REFLEX_NAMES",
    "SCALE_SOURCES",
    "IdentificationError",
    "IdentificationOptions",
    "IdentificationResult",
    "check_pendulum",
    "identify_pendulum",
    "identify_segments",
    "identify_tracking",
    "rows_from_simulation",
    "simulate_angles",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value
