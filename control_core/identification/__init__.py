"""Identification of the shank's dynamics (eq. 1) from pendulum tests or tracking sessions.

Needs scipy (the ``identify`` extra). Entry points: :func:`identify_pendulum`,
:func:`identify_tracking`, :func:`identify_segments`; results are
:class:`IdentificationResult`; bad data raise :class:`IdentificationError`.
"""

from control_core.identification.errors import IdentificationError
from control_core.identification.fit import check_pendulum, identify_pendulum, identify_segments
from control_core.identification.model import PARAM_NAMES, REFLEX_NAMES, simulate_angles
from control_core.identification.options import IdentificationOptions
from control_core.identification.result import SCALE_SOURCES, IdentificationResult
from control_core.identification.tracking import identify_tracking, rows_from_simulation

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
