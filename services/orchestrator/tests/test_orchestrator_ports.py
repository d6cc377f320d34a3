"""The loop's calls ride through a service or the router restarting: nobody serving a key is tried again for a
while, then reported."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import NoResponder
from asbuilt.core.messages.camera import Camera
from asbuilt.core.messages.graph import SceneGraph
from asbuilt.core.messages.masks import MaskSet, SegmentRequest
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


def test_the_loop_asks_the_segmenter_for_parts(zenoh_router):
    """The loop assembles objects in 3D itself, so it asks for the parts the image separates."""
    seen: list[SegmentRequest] = []

    def answer(req: SegmentRequest) -> MaskSet:
        seen.append(req)
        return MaskSet.from_dense(np.zeros((0, 8, 8), bool), np.zeros(0, np.float32))

    with Bus("orchestrator-test") as caller, Bus("segmenter-test") as server:
        server.serve(keys.SEGMENT, answer)
        cam = Camera(width=8, height=8, K=[[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]], world_to_camera=np.eye(4).tolist())
        BusPorts(caller).segment(np.zeros((8, 8, 3), np.uint8), np.ones((8, 8), np.float32), cam)
    assert [r.granularity for r in seen] == ["parts"]
