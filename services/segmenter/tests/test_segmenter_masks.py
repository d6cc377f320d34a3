"""MaskSet packing: dense (M, H, W) masks survive pack/unpack and the bus codec exactly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asbuilt.core import codec
from asbuilt.core.messages.masks import MaskSet
from asbuilt.core.messages import Camera
from asbuilt.core.messages.masks import SegmentRequest
from asbuilt.segmenter.backends.classical import ClassicalSegmenter
from asbuilt.segmenter.evaluate import best_match_ious, mask_best_ious
from asbuilt.segmenter.service import SegmenterService
from asbuilt.segmenter.testing import Box, render, room


@settings(max_examples=40, deadline=None)
@given(m=st.integers(0, 5), h=st.integers(1, 17), w=st.integers(1, 19), seed=st.integers(0, 2**31 - 1))
def test_pack_unpack_round_trip(m, h, w, seed):
    rng = np.random.default_rng(seed)
    masks = rng.random((m, h, w)) < 0.4
    scores = rng.random(m).astype(np.float32)
    ms = MaskSet.from_dense(masks, scores, backend="x")
    assert (ms.width, ms.height, len(ms)) == (w, h, m)
    assert np.array_equal(ms.dense(), masks)
    back = codec.decode_model(codec.encode_model(ms), MaskSet)
    assert np.array_equal(back.dense(), masks) and np.array_equal(back.scores, scores)


def test_scores_out_of_range_are_refused():
    with pytest.raises(ValueError):
        MaskSet.from_dense(np.zeros((1, 2, 2), bool), np.array([1.5]))


def test_service_returns_packed_non_overlapping_masks():
    v = render(room() + [Box((0.2, 1.0, 3.0), (0.4, 0.4, 0.4))], 160, 120)
    cam = Camera(width=160, height=120, K=v.K.tolist(), world_to_camera=np.eye(4).tolist())
    req = SegmentRequest(rgb=v.rgb, depth_m=v.depth_m, camera=cam)
    out = SegmenterService(ClassicalSegmenter()).segment(req)
    dense = out.dense()
    assert out.backend == "classical" and (out.width, out.height) == (160, 120)
    assert dense.shape[0] == out.scores.shape[0]
    assert dense.sum(0).max() <= 1
    assert min(best_match_ious(dense, v.faces, min_gt_px=300).values()) > 0.85
    cut = float(np.median(out.scores))
    high = SegmenterService(ClassicalSegmenter(), min_score=cut).segment(req)
    assert (high.scores >= cut).all() and 0 < len(high) < len(out)


def test_best_match_and_mask_ious_on_known_overlaps():
    gt = np.full((20, 40), -1, np.int32)
    gt[:, :20] = 3
    gt[:10, 20:] = 7
    masks = np.zeros((2, 20, 40), bool)
    masks[0, :, :10] = True  # half of object 3
    masks[1, :10, 20:] = True  # exactly object 7
    assert best_match_ious(masks, gt, min_gt_px=100) == pytest.approx({3: 0.5, 7: 1.0})
    assert best_match_ious(masks, gt, min_gt_px=300) == pytest.approx({3: 0.5})
    assert mask_best_ious(masks, gt) == pytest.approx([0.5, 1.0])
    assert best_match_ious(masks[:0], gt, min_gt_px=100) == {3: 0.0, 7: 0.0}
