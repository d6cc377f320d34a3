"""The classical backend on ray-cast views: depth, crease and colour separation, scores, validity, no overlaps."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from asbuilt.segmenter.backends.classical import ClassicalSegmenter
from asbuilt.segmenter.evaluate import best_match_ious
from asbuilt.segmenter.testing import Box, Cylinder, Rect, render, room
from asbuilt.segmenter.views import View, normals_from_depth

W, H = 240, 180
GREY = (185, 180, 172)


def _view(v, *, normals: str = "depth", with_depth: bool = True) -> View:
    valid = v.depth_m > 0
    if not with_depth:
        return View(v.rgb, None, None, np.ones(valid.shape, bool), None)
    n = v.normals if normals == "exact" else normals_from_depth(v.depth_m, v.K, valid)
    return View(v.rgb, v.depth_m, n, valid & np.isfinite(n[..., 0]), v.K)


def _segment(v, **kw):
    out = ClassicalSegmenter().segment(_view(v, **kw))
    return out.masks, out.scores


def _assert_partition(masks: np.ndarray, valid: np.ndarray) -> None:
    cover = masks.sum(0)
    assert cover.max() <= 1, "a pixel is in two masks"
    assert not cover[~valid].any(), "a mask covers an invalid pixel"


def test_same_colour_surfaces_at_different_depths_are_separated():
    shapes = [
        Rect((0, 0, 6.0), (1, 0, 0), (0, 1, 0), colour=GREY),
        Rect((-0.6, 0.0, 3.0), (1, 0, 0), (0, 1, 0), (0.7, 0.8), colour=GREY),
        Rect((1.0, -0.3, 4.5), (1, 0, 0), (0, 1, 0), (0.5, 0.6), colour=GREY),
    ]
    v = render(shapes, W, H, seed=3)
    masks, _ = _segment(v)
    ious = best_match_ious(masks, v.instance)
    assert set(ious) == {0, 1, 2}
    assert min(ious.values()) > 0.9, ious


def test_wall_ceiling_crease_splits_same_colour_planes():
    v = render(room(wall=GREY, ceiling=GREY, floor=GREY), W, H, seed=4)
    masks, _ = _segment(v)
    ious = best_match_ious(masks, v.instance)
    assert set(ious) == {0, 1, 2, 3, 4}
    assert min(ious.values()) > 0.9, ious
    _assert_partition(masks, v.depth_m > 0)


def test_crease_from_given_normals_without_camera():
    v = render(room(wall=GREY, ceiling=GREY, floor=GREY), W, H, seed=5)
    valid = v.depth_m > 0
    out = ClassicalSegmenter().segment(View(v.rgb, v.depth_m, v.normals, valid, None))
    ious = best_match_ious(out.masks, v.instance)
    assert min(ious.values()) > 0.9, ious


def test_box_faces_are_separate_planar_regions_and_a_column_is_one_region():
    shapes = room() + [
        Box((-0.7, 1.0, 3.2), (0.4, 0.4, 0.4), rotation=((0.8, 0, 0.6), (0, 1, 0), (-0.6, 0, 0.8)), colour=(200, 80, 60)),
        Cylinder((0.9, 0.0, 3.5), (0, 1, 0), 0.3, 1.4, colour=(60, 90, 200)),
    ]
    v = render(shapes, W, H, seed=6)
    masks, scores = _segment(v)
    ious = best_match_ious(masks, v.faces, min_gt_px=300)
    box_faces = [k for k in ious if k // 6 == 5]
    assert len(box_faces) >= 2 and min(ious[k] for k in box_faces) > 0.85, ious
    assert ious[6 * 6] > 0.9, ious
    _assert_partition(masks, v.depth_m > 0)
    assert ((scores >= 0) & (scores <= 1)).all()


def test_colour_only_view_splits_colour_patches():
    shapes = [
        Rect((0, 0, 4.0), (1, 0, 0), (0, 1, 0), colour=GREY),
        Rect((-0.5, 0.0, 3.99), (1, 0, 0), (0, 1, 0), (0.5, 0.6), colour=(90, 120, 180)),
        Rect((0.9, 0.2, 3.99), (1, 0, 0), (0, 1, 0), (0.3, 0.4), colour=(150, 110, 70)),
    ]
    v = render(shapes, W, H, seed=7)
    masks, _ = _segment(v, with_depth=False)
    ious = best_match_ious(masks, v.instance)
    assert min(ious.values()) > 0.9, ious
    assert masks.sum(0).max() <= 1


def test_invalid_depth_is_left_out_and_masks_never_overlap():
    shapes = [
        Rect((0, 0.9, 0), (1, 0, 0), (0, 0, 1), colour=(120, 110, 100)),
        Box((0.0, 0.5, 3.0), (0.5, 0.4, 0.4), colour=(60, 160, 90)),
    ]
    v = render(shapes, W, H, seed=8)
    depth = v.depth_m.copy()
    depth[40:60, 100:140] = np.nan
    depth[0:5] = -1.0
    valid = np.isfinite(depth) & (depth > 0)
    n = normals_from_depth(depth, v.K, valid)
    view = View(v.rgb, depth, n, valid & np.isfinite(n[..., 0]), v.K)
    out = ClassicalSegmenter().segment(view)
    assert (v.depth_m == 0).any() and len(out.masks) >= 2
    _assert_partition(out.masks, valid)
    assert out.masks.sum(0)[valid].mean() > 0.95
    ious = best_match_ious(out.masks, np.where(valid, v.instance, -1))
    assert min(ious.values()) > 0.9, ious


def test_clean_objects_score_higher_than_ragged_ambiguous_regions():
    shapes = room() + [
        Box((-0.6, 1.0, 3.0), (0.4, 0.4, 0.4), colour=(200, 80, 60)),
        Rect((0.8, 0.1, 4.99), (1, 0, 0), (0, 1, 0), (0.4, 0.9), colour=(140, 100, 60)),
    ]
    v = render(shapes, W, H, seed=9)
    view = _view(v)
    seg = ClassicalSegmenter()
    labels = np.where(v.instance >= 0, v.instance + 1, 0).astype(np.int32)
    rng = np.random.default_rng(0)
    wall = v.instance == 2
    blob = np.zeros(wall.shape)
    blob[rng.integers(0, H, 60), rng.integers(0, W, 60)] = 1
    blob = cv2.GaussianBlur(blob, (0, 0), 6) > 0.004
    stain = blob & wall
    assert stain.sum() > 400
    labels[stain] = labels.max() + 1
    scores = seg.score_labels(view, labels)
    assert scores.shape == (8,)
    clean = np.delete(scores[:-1], 2)  # every object but the back wall, whose contour now runs along the stain
    assert clean.min() >= 0.7, scores
    assert scores[-1] < 0.7 and scores[-1] < clean.min() - 0.15, scores


@pytest.mark.parametrize("seed", [11, 12])
def test_segment_scores_in_range_and_clean_room_objects_scored_high(seed):
    rng = np.random.default_rng(seed)
    shapes = room(wall=tuple(int(c) for c in rng.integers(150, 220, 3))) + [
        Box((float(rng.uniform(-1, 1)), 1.0, float(rng.uniform(2.5, 4))), (0.35, 0.4, 0.3), colour=(200, 70, 60)),
    ]
    v = render(shapes, W, H, seed=seed)
    masks, scores = _segment(v)
    ious = best_match_ious(masks, v.faces)
    for gt_id, iou in ious.items():
        assert iou > 0.9, (gt_id, ious)
    best = [int(np.argmax([(m & (v.faces == g)).sum() for m in masks])) for g in ious]
    assert (scores[best] >= 0.7).all(), scores


def _soft(v):
    """The view with its colours blurred like a splat render (soft edges of about two pixels)."""
    v.rgb = cv2.GaussianBlur(v.rgb, (0, 0), 1.2)
    return v


@pytest.mark.parametrize("seed", [21, 22])
def test_bright_panel_flush_with_the_ceiling_is_its_own_mask(seed):
    rng = np.random.default_rng(seed)
    ceiling = tuple(int(c) for c in rng.integers(195, 210, 3))
    panel = tuple(min(255, c + int(rng.integers(16, 22))) for c in ceiling)
    x, z = float(rng.uniform(-0.6, 0.6)), float(rng.uniform(3.4, 3.8))
    shapes = room(ceiling=ceiling, above_m=1.3) + [
        Rect((x, -1.2999, z), (1, 0, 0), (0, 0, 1), (0.4, 0.4), colour=panel),
    ]
    v = _soft(render(shapes, W, H, seed=seed, light=(0.3, 0.8, -0.5)))
    masks, _ = _segment(v)
    ious = best_match_ious(masks, v.instance, min_gt_px=100)
    assert ious[5] > 0.75, ious
    assert ious[1] > 0.85, ious
    _assert_partition(masks, v.depth_m > 0)
    off = ClassicalSegmenter(patch_delta_e=0).segment(_view(v))
    assert best_match_ious(off.masks, v.instance, min_gt_px=100)[5] < ious[5]


@pytest.mark.parametrize("seed", [31, 32])
def test_thin_pipe_in_front_of_a_wall_is_one_mask(seed):
    """A pipe whose colour shifts along its length (shading, grime) is one mask, and the wall behind it too."""
    rng = np.random.default_rng(seed)
    tilt = float(rng.uniform(-0.3, 0.3))
    axis = np.array([np.cos(tilt), np.sin(tilt), 0.0])
    radius = float(rng.uniform(0.05, 0.08))
    centre = np.array([0.0, -0.2, 3.8])
    pipe = rng.integers(100, 140, 3)
    shades = (0, 16, -12)
    shapes = room(wall=GREY) + [
        Cylinder(tuple(centre + 1.0 * (k - 1) * axis), tuple(axis), radius, 0.5,
                 colour=tuple(int(c + d) for c in pipe))
        for k, d in enumerate(shades)
    ]
    v = _soft(render(shapes, W, H, seed=seed))
    masks, _ = _segment(v)
    gt = np.where(v.instance >= 5, 5, v.instance)
    ious = best_match_ious(masks, gt, min_gt_px=100)
    assert ious[5] > 0.7, ious
    assert ious[2] > 0.85, ious
    _assert_partition(masks, v.depth_m > 0)
