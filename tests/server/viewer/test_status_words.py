"""The 3D view's status line speaks as the dashboard does: words, degrees, no loop figures."""

from __future__ import annotations

import math

from server.viewer.plots import status_markdown

RUNNING = {
    "state": "running",
    "session_id": 12,
    "t_s": 3.24,
    "rmse_rad": math.radians(1.3),
    "timing": {"ticks": 3240, "achieved_rate_hz": 999.0, "lateness_p99_us": 1.0, "missed_ticks": 0},
}


def test_a_running_session_in_words_and_degrees() -> None:
    line = status_markdown(RUNNING).splitlines()[0]
    assert line == "**Running** · session 12 · 3 s · tracking error (RMSE) 1.3°  ", line
    # It read "RMSE 22.3 mrad · loop 999 Hz, p99 late 1 us, missed 0".
    for engineering in ("mrad", "Hz", "us", "missed"):
        assert engineering not in status_markdown(RUNNING)


def test_the_leg_brought_to_rest_and_the_last_ending_in_words() -> None:
    assert status_markdown({**RUNNING, "state": "stopping"}).startswith("**Bringing the leg to rest** · session 12")
    idle = status_markdown({"state": "idle", "session_id": 12, "rmse_rad": None, "ending": "estopped"})
    assert idle.splitlines()[:2] == ["**Idle** · session 12  ", "last session: Ended by E-STOP  "]
    faulted = status_markdown({"state": "faulted", "session_id": 3, "ending": "faulted"})
    assert faulted.startswith("**Stopped by a safety check** · session 3")
