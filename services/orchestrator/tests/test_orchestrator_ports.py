"""The loop's calls ride through a service or the router restarting: nobody serving a key is tried again for a
while, then reported."""

from __future__ import annotations

import threading
import time

import pytest

from asbuilt.core.bus import Bus
from asbuilt.core.errors import NoResponder
from asbuilt.core.messages.graph import SceneGraph
from asbuilt.core.messages.reasoner import ReasonRequest, ReasonResult
from asbuilt.orchestrator.ports import BusPorts, reason_endpoint


def _answer(_req: ReasonRequest) -> ReasonResult:
    return ReasonResult(graph=SceneGraph(), consistent=True, confident=True)


def test_a_call_waits_for_a_service_that_comes_back_and_gives_up_after_reconnect_s(zenoh_router):
    with Bus("orchestrator-test") as caller, Bus("reasoner-test") as server:
        ports = BusPorts(caller, reconnect_s=0.0)
        with pytest.raises(NoResponder):
            ports.reason(ReasonRequest(instances=[]))
        threading.Timer(1.5, lambda: server.serve(reason_endpoint(), _answer)).start()
        ports = BusPorts(caller, reconnect_s=20.0)
        t0 = time.monotonic()
        assert isinstance(ports.reason(ReasonRequest(instances=[])), ReasonResult)
        assert 1.0 < time.monotonic() - t0 < 15.0
