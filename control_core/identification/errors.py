"""The one error of the identification: the data cannot give a trustworthy model."""

from __future__ import annotations


class IdentificationError(ValueError):
    """The data do not allow a trustworthy fit; ``reason`` says why.

    The message reads ``cannot identify: <reason>``.
    """

    def __init__(self, reason: str) -> None:
        super().__init__(f"cannot identify: {reason}")
        self.reason = reason
