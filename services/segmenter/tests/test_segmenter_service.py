"""The segmenter process over a real zenoh router: SEGMENT answers, typed input errors, health, start-up failure."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import InputError
from asbuilt.core.messages import Camera
from asbuilt.core.messages.jobs import Empty
from asbuilt.core.messages.masks import SegmentRequest
from asbuilt.segmenter.evaluate import best_match_ious
from asbuilt.segmenter.testing import Box, Cylinder, render, room


def _wait(pred, timeout_s: float = 20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.1)
    return pred()


@pytest.fixture
def segmenter(zenoh_router):
    env = {**os.environ, "ASBUILT_SEGMENTER_BACKEND": "classical"}
    proc = subprocess.Popen([sys.executable, "-m", "asbuilt.segmenter"], env=env, stderr=subprocess.PIPE)
    bus = Bus("segmenter-test")
    try:
        assert _wait(lambda: bus.alive("segmenter").get("segmenter") or proc.poll() is not None)
        assert proc.poll() is None, proc.stderr.read().decode()
        yield bus
    finally:
        bus.close()
        proc.terminate()
        proc.wait(10)


def test_segment_over_the_bus(segmenter):
    v = render(room() + [Box((-0.4, 1.0, 3.0), (0.4, 0.4, 0.4)), Cylinder((0.9, 0.0, 3.5), (0, 1, 0), 0.3, 1.4)],
               160, 120, seed=2)
    cam = Camera(width=160, height=120, K=v.K.tolist(), world_to_camera=np.eye(4).tolist())
    out = segmenter.request(keys.SEGMENT, SegmentRequest(rgb=v.rgb, depth_m=v.depth_m, camera=cam), timeout_s=30)
    masks = out.dense()
    assert out.backend == "classical" and masks.shape[1:] == (120, 160)
    assert masks.sum(0).max() <= 1
    assert out.scores.dtype == np.float32 and ((out.scores >= 0) & (out.scores <= 1)).all()
    ious = best_match_ious(masks, v.faces, min_gt_px=200)
    assert len(ious) >= 7 and min(ious.values()) > 0.85, ious
    health = segmenter.request(keys.HEALTH.at(service="segmenter"), Empty(), timeout_s=5)
    assert health.backend == "classical" and "segment" in health.capabilities


def test_bad_requests_get_typed_input_errors(segmenter):
    rgb = np.zeros((40, 50, 3), np.uint8)
    with pytest.raises(InputError, match="depth_m must have shape"):
        segmenter.request(keys.SEGMENT, SegmentRequest(rgb=rgb, depth_m=np.ones((40, 51), np.float32)), timeout_s=10)
    with pytest.raises(InputError, match="rgb must be uint8"):
        segmenter.request(keys.SEGMENT, SegmentRequest(rgb=rgb.astype(np.int16)), timeout_s=10)
    ok = segmenter.request(keys.SEGMENT, SegmentRequest(rgb=rgb), timeout_s=10)
    assert ok.width == 50 and ok.height == 40


def test_sam_without_checkpoint_fails_at_start_naming_the_setting(zenoh_router):
    env = {**os.environ, "ASBUILT_SEGMENTER_BACKEND": "sam", "ASBUILT_SEGMENTER_SAM_CHECKPOINT": ""}
    done = subprocess.run([sys.executable, "-m", "asbuilt.segmenter"], env=env, capture_output=True, timeout=60)
    assert done.returncode == 2
    assert b"ASBUILT_SEGMENTER_SAM_CHECKPOINT" in done.stderr


def test_unknown_backend_fails_at_start(zenoh_router):
    env = {**os.environ, "ASBUILT_SEGMENTER_BACKEND": "magic"}
    done = subprocess.run([sys.executable, "-m", "asbuilt.segmenter"], env=env, capture_output=True, timeout=60)
    assert done.returncode == 2
    assert b"ASBUILT_SEGMENTER_BACKEND must be one of classical, sam" in done.stderr
