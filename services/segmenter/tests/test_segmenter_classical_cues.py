"""The classical backend's cues for joints, necks, islands, shards and grown patches, each against the same
view with that cue turned off."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from asbuilt.segmenter.backends.classical import ClassicalSegmenter, _Features
from asbuilt.segmenter.evaluate import best_match_ious
from asbuilt.segmenter.testing import Box, Rect, intrinsics, render, room
from asbuilt.segmenter.views import View

W, H = 240, 180
WALL = (186, 182, 176)


def _flat_view(rgb: np.ndarray, normals: np.ndarray | None = None, depth_m: float = 3.0) -> View:
    """A view of a wall facing the camera at `depth_m`, with the given colours and (optionally) normals."""
    h, w = rgb.shape[:2]
    depth = np.full((h, w), depth_m, np.float32)
    if normals is None:
        normals = np.zeros((h, w, 3), np.float32)
        normals[..., 2] = -1.0
    return View(np.ascontiguousarray(rgb), depth, normals.astype(np.float32), np.ones((h, w), bool), intrinsics(w, h))


def _noisy(colour, seed: int, h: int = H, w: int = W) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rgb = np.asarray(colour, float)[None, None, :] + rng.normal(0.0, 2.0, (h, w, 3))
    return np.clip(rgb, 0, 255).astype(np.uint8)


def _masks_covering(masks: np.ndarray, region: np.ndarray, share: float = 0.1) -> int:
    """How many masks cover at least `share` of `region`."""
    return int(sum(1 for m in masks if (m & region).sum() >= share * region.sum()))


@pytest.mark.parametrize("seed", [1, 2])
def test_a_joint_between_coplanar_panels_parts_them(seed):
    """Same colour, same plane: only the render-smeared side faces of a sub-pixel joint (a dip of the
    normals three pixels wide) tell two partition fronts apart."""
    rng = np.random.default_rng(seed)
    x = int(rng.integers(100, 140))
    normals = np.zeros((H, W, 3), np.float32)
    normals[..., 2] = -1.0
    for dx, tilt in zip((-1, 0, 1), (25.0, 50.0, 25.0)):
        t = np.radians(tilt)
        normals[:, x + dx] = (np.sin(t), 0.0, -np.cos(t))
    view = _flat_view(_noisy(WALL, seed), normals)
    left = np.zeros((H, W), bool)
    left[:, : x - 1] = True
    right = np.zeros((H, W), bool)
    right[:, x + 2:] = True
    on = ClassicalSegmenter().segment(view).masks
    off = ClassicalSegmenter(groove_span_px=0).segment(view).masks
    assert _masks_covering(off, left | right, 0.6) == 1
    best = [max(((m & side).sum() / (m | side).sum()) for m in on) for side in (left, right)]
    assert min(best) > 0.9, best


def test_a_smooth_curve_is_no_joint():
    """Normals turning steadily across a barrel vault carry no groove: it stays one region."""
    u = (np.arange(W) - W / 2) / W
    t = np.radians(60.0) * u
    normals = np.zeros((H, W, 3), np.float32)
    normals[..., 0] = np.sin(t)[None, :]
    normals[..., 2] = -np.cos(t)[None, :]
    masks = ClassicalSegmenter().segment(_flat_view(_noisy(WALL, 3), normals)).masks
    assert len(masks) == 1


@pytest.mark.parametrize("seed", [4, 5])
def test_a_gap_in_an_edge_does_not_join_the_regions_on_its_two_sides(seed):
    """Two panels of different colour whose edge fades into a smooth blend for six rows: the seed
    regions meet at a narrow neck there."""
    rng = np.random.default_rng(seed)
    x, gap = int(rng.integers(100, 140)), int(rng.integers(60, 120))
    other = (150, 160, 186)
    rgb = _noisy(WALL, seed).astype(float)
    rgb[:, x:] = _noisy(other, seed + 1)[:, x:]
    ramp = np.clip((np.arange(W) - (x - 8)) / 16.0, 0.0, 1.0)[:, None]
    rgb[gap:gap + 6] = (1 - ramp) * np.asarray(WALL, float) + ramp * np.asarray(other, float)
    view = _flat_view(np.clip(rgb, 0, 255).astype(np.uint8))
    left = np.zeros((H, W), bool)
    left[:, :x] = True
    right = np.zeros((H, W), bool)
    right[:, x:] = True
    off = ClassicalSegmenter(neck_px=0).segment(view).masks
    assert _masks_covering(off, left | right, 0.6) == 1
    on = ClassicalSegmenter().segment(view).masks
    best = [max(((m & side).sum() / (m | side).sum()) for m in on) for side in (left, right)]
    assert min(best) > 0.9, best


def _window_scene(seed: int) -> tuple[list, list[int]]:
    """A room whose back wall holds a window: two panes with a wall-coloured mullion between them and a
    white sill board below; returns the shapes and the indices of the window's parts."""
    rng = np.random.default_rng(seed)
    cx, cy, z = float(rng.uniform(-0.4, 0.4)), float(rng.uniform(-0.5, -0.2)), 3.0
    glass = (90, 120, 150)
    parts = [
        Rect((cx - 0.2, cy, z - 0.03), (1, 0, 0), (0, 1, 0), (0.17, 0.3), glass),
        Rect((cx + 0.2, cy, z - 0.03), (1, 0, 0), (0, 1, 0), (0.17, 0.3), glass),
        Box((cx, cy + 0.33, z - 0.04), (0.42, 0.025, 0.04), colour=(235, 235, 232)),
    ]
    shapes = room(wall=WALL, depth_m=z) + parts
    return shapes, list(range(len(shapes) - len(parts), len(shapes)))


@pytest.mark.parametrize("seed", [6, 7])
def test_a_windows_panes_mullion_and_sill_are_one_mask(seed):
    shapes, parts = _window_scene(seed)
    v = render(shapes, W, H, seed=seed)
    v.rgb = cv2.GaussianBlur(v.rgb, (0, 0), 1.0)
    part_px = np.isin(v.instance, parts)
    hull = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(hull, cv2.convexHull(np.argwhere(part_px)[:, ::-1].astype(np.int32)), 1)
    gt = np.where(hull.astype(bool), 99, v.instance)
    valid = v.depth_m > 0
    view = View(v.rgb, v.depth_m, v.normals, valid, v.K)
    on = best_match_ious(ClassicalSegmenter().segment(view).masks, gt)
    off = best_match_ious(ClassicalSegmenter(island_solidity=0).segment(view).masks, gt)
    assert on[99] > 0.85, on
    assert off[99] < 0.7, off
    assert on[2] > 0.9, on


@pytest.mark.parametrize("seed", [8, 9])
def test_shards_of_a_textured_frame_go_to_their_most_similar_neighbours(seed):
    """Label level: a strip of small regions (a blotchy architrave broken up) between a dark door leaf and
    a light wall, each touching both; each shard joins the side whose colour it shares, nothing else moves."""
    rng = np.random.default_rng(seed)
    x0, x1, dark, light = 110, 122, (60, 64, 110), WALL
    rgb = _noisy(light, seed).astype(float)
    rgb[:, x1:] = _noisy(dark, seed + 1)[:, x1:]
    labels = np.ones((H, W), np.int32)
    labels[:, x1:] = 2
    like_dark = np.zeros((H, W), bool)
    nxt = 3
    for y in range(0, H, 12):
        side = bool(rng.random() < 0.5)
        rgb[y:y + 12, x0:x1] = dark if side else light
        like_dark[y:y + 12, x0:x1] = side
        labels[y:y + 12, x0:x1] = nxt
        nxt += 1
    view = _flat_view(np.clip(rgb, 0, 255).astype(np.uint8))
    seg = ClassicalSegmenter()
    f = _Features.build(view, seg._span())
    out = seg._absorb_shards(f, labels, min_area=22)
    ends = (labels == 3) | (labels == nxt - 1)  # one small neighbour each: not shards
    inner = np.zeros((H, W), bool)
    inner[:, x0:x1] = True
    inner &= ~ends
    assert (out[~inner] == labels[~inner]).all()
    assert (out[inner] == np.where(like_dark[inner], 2, 1)).all()
    kept = ClassicalSegmenter(shard_factor=0)._absorb_shards(f, labels, min_area=22)
    assert (kept == labels).all()


@pytest.mark.parametrize("seed", [10, 11])
def test_a_luminaire_mask_reaches_its_frame(seed):
    """A luminaire hangs 4 cm below the ceiling: a diffuser whose brightness falls off towards its edges
    in a grey frame. Its mask grows from the bright colour patch out to the frame's outline."""
    rng = np.random.default_rng(seed)
    x, z = float(rng.uniform(-0.5, 0.5)), float(rng.uniform(2.4, 2.8))
    shapes = room(ceiling=(200, 200, 196), above_m=1.3) + [
        Box((x, -1.28, z), (0.35, 0.02, 0.35), colour=(186, 186, 182)),
        Rect((x, -1.2599, z), (1, 0, 0), (0, 0, 1), (0.32, 0.32), colour=(236, 236, 228)),
    ]
    v = render(shapes, W, H, seed=seed, light=(0.3, 0.8, -0.5))
    yy, xx = np.nonzero(v.instance == 6)
    r2 = ((yy - yy.mean()) / (np.ptp(yy) + 1) * 2) ** 2 + ((xx - xx.mean()) / (np.ptp(xx) + 1) * 2) ** 2
    rgb = v.rgb.astype(float)
    base = rgb[v.instance == 1].mean(0)
    rgb[yy, xx] = base + (rgb[yy, xx] - base) * (1.0 - 0.75 * np.clip(r2, 0, 1))[:, None]
    v.rgb = cv2.GaussianBlur(np.clip(rgb, 0, 255).astype(np.uint8), (0, 0), 1.2)
    gt = np.where(v.instance == 6, 5, v.instance)
    view = View(v.rgb, v.depth_m, v.normals, v.depth_m > 0, v.K)
    on = best_match_ious(ClassicalSegmenter().segment(view).masks, gt, min_gt_px=100)
    off = best_match_ious(ClassicalSegmenter(patch_grow=False).segment(view).masks, gt, min_gt_px=100)
    assert on[5] > 0.75, on
    assert on[5] > off[5] + 0.1, (on[5], off[5])


def test_parts_granularity_leaves_the_inferred_joins_out():
    """The window scene asked for parts: the same masks as with every object cue turned off."""
    shapes, _ = _window_scene(6)
    v = render(shapes, W, H, seed=6)
    valid = v.depth_m > 0
    parts = View(v.rgb, v.depth_m, v.normals, valid, v.K, granularity="parts")
    objects = View(v.rgb, v.depth_m, v.normals, valid, v.K)
    bare = ClassicalSegmenter(groove_span_px=0, neck_px=0, patch_grow=False, island_solidity=0, shard_factor=0)
    a = ClassicalSegmenter().label_map(parts)[0]
    assert (a == bare.label_map(objects)[0]).all()
    assert not (a == ClassicalSegmenter().label_map(objects)[0]).all()
