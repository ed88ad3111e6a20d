"""Real-time scheduling for the calling thread (the control loop, its helpers, the emulated motor)."""

from __future__ import annotations

import os


def request_realtime_priority(priority: int = 50) -> bool:
    """Ask for SCHED_FIFO for the calling thread; True when the OS granted it."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        # On Linux, pid 0 designates the calling thread.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError):
        return False
    return True
