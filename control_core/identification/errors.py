"""The identification's errors: the data cannot give a trustworthy model, or the fit was stopped."""

from __future__ import annotations

from collections.abc import Callable


class IdentificationError(ValueError):
    """The data do not allow a trustworthy fit; ``reason`` says why.

    The message reads ``cannot identify: <reason>``.
    """

    def __init__(self, reason: str) -> None:
        super().__init__(f"cannot identify: {reason}")
        self.reason = reason


class IdentificationCancelledError(Exception):
    """The fit was asked to stop before it ended (its ``cancelled`` said so); nothing was identified."""

    def __init__(self) -> None:
        super().__init__("the identification was stopped before it ended")


Cancelled = Callable[[], bool]
"""Asked between simulations of a fit: True stops it (:class:`IdentificationCancelledError`)."""


def stop_if_cancelled(cancelled: Cancelled | None) -> None:
    """Raise :class:`IdentificationCancelledError` when ``cancelled`` says so."""
    if cancelled is not None and cancelled():
        raise IdentificationCancelledError
