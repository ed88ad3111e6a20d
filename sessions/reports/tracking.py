"""A recorded tracking session, identified: eq. 1 fitted with the torque the loop wrote.

In a tracking session the torque written to the actuator is recorded at every tick and
the wearer is relaxed, so the session alone fixes eq. 1 with its scale (J):
``scale_source`` is "tracking session" (:func:`control_core.identification.identify_tracking`).

:func:`analyse_tracking` answers in the shape of :func:`sessions.reports.pendulum.analyse`
for what a tracking session has (no trials, indices or swings): the identification,
the model the session ran with (``current``), the overrides accepting it would set and
those outside what a subject may have. Short runs of skipped deadlines are filled in
first, as for a pendulum test.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from control_core.identification.errors import Cancelled
from sessions.reports.pendulum import PendulumRecord, out_of_range, proposed_overrides

TRACKING_SOURCE = "tracking"
"""``options.source`` and ``result.source`` of an identification from a tracking session."""


def analyse_tracking(
    record: PendulumRecord,
    *,
    actuator_delay_ticks: int | None = None,
    base_overrides: Mapping[str, Any] | None = None,
    cancelled: Cancelled | None = None,
) -> dict[str, Any]:
    """The identified model of a tracking session and what accepting it would set.

    Args:
        record: The session's configuration and samples.
        actuator_delay_ticks: Ticks between writing a torque and its acting; None: estimated
            (:func:`~control_core.identification.identify_tracking`).
        base_overrides: The subject's overrides, which the identified values replace.
        cancelled: Asked during the fits; True stops them (``IdentificationCancelledError``).

    Raises:
        IdentificationError: The data cannot be identified (``cannot identify: ...``):
            too short, aborted by a safe stop, saturated, unevenly sampled, or a fit
            that does not describe them.
    """
    from control_core.identification import identify_tracking

    columns, filled = record.even_columns()
    result = identify_tracking(columns, actuator_delay_ticks=actuator_delay_ticks, cancelled=cancelled)
    model = record.model
    proposed = proposed_overrides(result, base_overrides or {})
    return {
        "source": TRACKING_SOURCE,
        "identification": result.to_dict(),
        "reflex_fitted": False,
        "filled_samples": filled,
        "current": None if model is None else model.paper_symbols(),
        "proposed_overrides": proposed,
        "out_of_range": out_of_range(proposed),
    }
