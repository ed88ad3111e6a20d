"""Waiting on the real app over REST: for the loop to be idle, for an identification to end."""

from __future__ import annotations

import time
from typing import Any

import httpx


def wait_idle(client: httpx.Client, timeout_s: float = 40.0) -> None:
    """Wait until no session runs or stops (fails after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while client.get("/api/status").json()["state"] in ("running", "stopping"):
        assert time.monotonic() < deadline, "the session did not end"
        time.sleep(0.05)


def wait_identified(client: httpx.Client, identification_id: int, timeout_s: float = 60.0) -> dict[str, Any]:
    """The identification once it is no longer ``running`` (fails after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while True:
        run = client.get(f"/api/identifications/{identification_id}").json()
        if run["status"] != "running":
            return dict(run)
        assert time.monotonic() < deadline, "the identification did not finish"
        time.sleep(0.1)
