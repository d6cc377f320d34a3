"""The stack's children end with their supervisor, even when it is SIGKILLed and cannot stop them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from asbuilt.core.lifetime import SUPERVISOR_ENV
from asbuilt.core.net import free_port

PARENT = """
import os, subprocess, sys
env = dict(os.environ)
env[{env!r}] = str(os.getpid())
child = subprocess.Popen([sys.executable, "-m", "asbuilt.core.router", "--listen", "tcp/127.0.0.1:{port}"], env=env,
                         start_new_session=True)
print(child.pid, flush=True)
sys.stdin.read()
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] != "Z"


def test_a_router_started_by_a_supervisor_stops_when_the_supervisor_is_killed():
    code = PARENT.format(env=SUPERVISOR_ENV, port=free_port())
    parent = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        time.sleep(1.0)
        assert _alive(child)
        parent.send_signal(signal.SIGKILL)
        parent.wait(5)
        deadline = time.monotonic() + 10
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(child)
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
