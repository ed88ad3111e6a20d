"""Schemathesis hooks of the API fuzz (:mod:`testbed.api_fuzz`, loaded through ``SCHEMATHESIS_HOOKS``).

A fuzzed ``POST /api/sessions`` that starts a session is e-stopped at once, so the fuzz
never leaves a session running (later starts answer 409 until it has stopped, which is
a valid answer too). The server's URL and token come from ``ORTHOSIS_FUZZ_URL`` and
``ORTHOSIS_FUZZ_TOKEN``.
"""

from __future__ import annotations

import os
from typing import Any

import requests
import schemathesis


@schemathesis.hook
def after_call(context: Any, case: Any, response: Any) -> None:
    """E-stop a session the fuzz just started."""
    if case.method.upper() == "POST" and case.path == "/api/sessions" and response.status_code == 201:
        token = os.environ.get("ORTHOSIS_FUZZ_TOKEN")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        requests.post(os.environ["ORTHOSIS_FUZZ_URL"] + "/api/estop", headers=headers, timeout=10)
