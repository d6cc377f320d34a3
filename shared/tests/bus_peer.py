"""A small service process for bus tests: echo, slow, failing and numpy endpoints (run as a script)."""

import sys
import time

import numpy as np

from asbuilt.core.bus import Bus, Endpoint
from asbuilt.core.errors import InputError
from asbuilt.core.messages.base import Message, NDArray
from asbuilt.core.service import run_service
from asbuilt.core.settings import ServiceSettings


class Ping(Message):
    text: str = ""
    sleep_s: float = 0.0
    fail: str = ""
    array: NDArray | None = None


class Pong(Message):
    text: str
    pid: int
    array: NDArray | None = None


ECHO = Endpoint("asbuilt/test/echo", Ping, Pong)


def handle(req: Ping) -> Pong:
    if req.sleep_s:
        time.sleep(req.sleep_s)
    if req.fail == "input":
        raise InputError("you asked for an input error")
    if req.fail == "crash":
        raise RuntimeError("boom")
    arr = None if req.array is None else np.asarray(req.array) * 2
    return Pong(text=req.text.upper(), pid=__import__("os").getpid(), array=arr)


def setup(bus: Bus, settings: ServiceSettings) -> None:
    bus.serve(ECHO, handle)


if __name__ == "__main__":
    sys.exit(run_service(sys.argv[1] if len(sys.argv) > 1 else "testpeer", ServiceSettings, setup))
