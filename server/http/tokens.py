"""The token itself: its cookie's name and the constant-time comparison (no web framework here).

Used by the app's checks (:mod:`server.http.auth`) and by the e-stop listener's process,
which imports nothing of the web stack.
"""

from __future__ import annotations

import hmac

COOKIE_NAME = "orthosis_token"


def token_matches(expected: str | None, presented: str | None) -> bool:
    """Constant-time comparison; True when no token is configured."""
    if not expected:
        return True
    if presented is None:
        return False
    return hmac.compare_digest(expected.encode(), presented.encode())
