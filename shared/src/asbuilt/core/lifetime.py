"""A supervised process ends with its supervisor: the stack's children stop once the process that started them is
gone, even when it was killed without a chance to stop them."""

from __future__ import annotations

import os
import threading

SUPERVISOR_ENV = "ASBUILT_SUPERVISOR_PID"


def supervisor_gone() -> bool:
    """True when a supervisor started this process (its pid in ASBUILT_SUPERVISOR_PID) and is no longer its parent."""
    pid = os.environ.get(SUPERVISOR_ENV, "")
    return pid.isdigit() and os.getppid() != int(pid)


def wait_for_stop(stop: threading.Event, poll_s: float = 0.5) -> str:
    """Block until `stop` is set ('signal') or the supervisor is gone ('supervisor gone'); returns which."""
    while not stop.wait(poll_s):
        if supervisor_gone():
            return "supervisor gone"
    return "signal"
