"""/livez and /readyz through real HTTP, with liveliness tokens of real processes."""

from __future__ import annotations

import sys
import time

import httpx

from asbuilt.core.keys import SERVICES

TOKEN_HOLDERS = """
import sys, threading
from asbuilt.core.bus import Bus
buses = [Bus(name, instance=f"{name}-holder") for name in sys.argv[1:]]
for b in buses:
    b.declare_liveliness()
print("tokens declared", flush=True)
threading.Event().wait()
"""
"""A process holding one real liveliness token per named service (one zenoh session each)."""


def _ready(url: str) -> httpx.Response:
    return httpx.get(url + "/readyz", timeout=5)


def _wait_for(url: str, pred, timeout_s: float) -> tuple[dict, float]:
    start = time.monotonic()
    body: dict = {}
    while time.monotonic() - start < timeout_s:
        body = _ready(url).json()
        if pred(body):
            return body, time.monotonic() - start
        time.sleep(0.1)
    raise AssertionError(f"condition not met in {timeout_s} s; last /readyz: {body}")


def test_livez_readyz_tokens_appear_and_killed_instance_disappears(start_gateway, start_proc) -> None:
    gw = start_gateway()
    r = httpx.get(gw.url + "/livez")
    assert r.status_code == 200 and r.json()["live"] is True
    assert "running without authentication" in gw.output()

    body, _ = _wait_for(gw.url, lambda b: b["services"]["gateway"]["instances"], 10)
    assert set(body["services"]) == set(SERVICES)
    assert body["ready"] is False
    assert _ready(gw.url).status_code == 200

    loc = start_proc([sys.executable, "-m", "asbuilt.localiser"], name="localiser", ASBUILT_INSTANCE_ID="localiser-t1")
    body, _ = _wait_for(gw.url, lambda b: "localiser-t1" in b["services"]["localiser"]["instances"], 15)
    assert body["services"]["localiser"]["instances"] == ["localiser-t1"]

    loc.kill9()
    body, took = _wait_for(gw.url, lambda b: not b["services"]["localiser"]["instances"], 15)
    assert took < 15
    assert body["ready"] is False

    others = [s for s in SERVICES if s != "gateway"]
    start_proc([sys.executable, "-c", TOKEN_HOLDERS, *others], name="holders")
    body, _ = _wait_for(gw.url, lambda b: b["ready"], 15)
    assert all(body["services"][s]["instances"] == [f"{s}-holder"] for s in others)
    assert _ready(gw.url).status_code == 200
