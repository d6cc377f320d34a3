"""/livez and /readyz through real HTTP, with liveliness tokens of real service processes."""

from __future__ import annotations

import sys
import time

import httpx

from asbuilt.core.keys import SERVICES


def _ready(url: str) -> httpx.Response:
    return httpx.get(url + "/readyz", timeout=5)


def _wait_for(url: str, pred, timeout_s: float) -> tuple[dict, float]:
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        body = _ready(url).json()
        if pred(body):
            return body, time.monotonic() - start
        time.sleep(0.1)
    raise AssertionError(f"condition not met in {timeout_s} s; last /readyz: {body}")


def test_livez_answers(start_gateway) -> None:
    gw = start_gateway()
    r = httpx.get(gw.url + "/livez")
    assert r.status_code == 200
    assert r.json()["live"] is True


def test_readyz_lists_gateway_and_drops_killed_instance(start_gateway, start_proc) -> None:
    gw = start_gateway()
    body, _ = _wait_for(gw.url, lambda b: b["services"]["gateway"]["instances"], 10)
    assert set(body["services"]) == set(SERVICES)
    assert body["ready"] is False
    assert _ready(gw.url).status_code == 503

    loc = start_proc([sys.executable, "-m", "asbuilt.localiser"], name="localiser", ASBUILT_INSTANCE_ID="localiser-t1")
    body, _ = _wait_for(gw.url, lambda b: "localiser-t1" in b["services"]["localiser"]["instances"], 15)
    assert body["services"]["localiser"]["instances"] == ["localiser-t1"]

    loc.kill9()
    body, took = _wait_for(gw.url, lambda b: not b["services"]["localiser"]["instances"], 15)
    assert took < 15
    assert body["ready"] is False
