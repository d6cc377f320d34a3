"""Request validation (bad input -> InputError naming the problem) and normals derived from depth."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.errors import InputError
from asbuilt.core.messages import Camera
from asbuilt.core.messages.masks import SegmentRequest
from asbuilt.segmenter.testing import Box, Rect, intrinsics, render
from asbuilt.segmenter.views import normals_from_depth, view_from_request

W, H = 64, 48


def _camera(w: int = W, h: int = H) -> Camera:
    return Camera(width=w, height=h, K=intrinsics(w, h).tolist(), world_to_camera=np.eye(4).tolist())


def _ok_arrays():
    rgb = np.zeros((H, W, 3), np.uint8)
    depth = np.full((H, W), 2.0, np.float32)
    return rgb, depth


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda r, d: dict(rgb=r.astype(np.float32)), "rgb must be uint8"),
        (lambda r, d: dict(rgb=r[..., 0]), r"rgb must have shape \(\?, \?, 3\)"),
        (lambda r, d: dict(rgb=np.zeros((H, W, 4), np.uint8)), r"rgb must have shape"),
        (lambda r, d: dict(rgb=np.zeros((4, 4, 3), np.uint8)), "8..16384 px"),
        (lambda r, d: dict(rgb=r, depth_m=d.astype(np.float64)), "depth_m must be float32"),
        (lambda r, d: dict(rgb=r, depth_m=d[:-1]), r"depth_m must have shape \(48, 64\)"),
        (lambda r, d: dict(rgb=r, depth_m=d, normals=np.zeros((H, W), np.float32)), "normals must have shape"),
        (lambda r, d: dict(rgb=r, depth_m=d, normals=np.zeros((H, W, 3), np.float16)), "normals must be float32"),
        (lambda r, d: dict(rgb=r, normals=np.zeros((H, W, 3), np.float32)), "without depth_m"),
        (lambda r, d: dict(rgb=r, depth_m=d, camera=_camera(W + 2, H)), "camera is 66x48 but rgb is 64x48"),
    ],
)
def test_bad_requests_are_input_errors(make, match):
    rgb, depth = _ok_arrays()
    with pytest.raises(InputError, match=match):
        view_from_request(SegmentRequest(**make(rgb, depth)))


def test_invalid_depth_and_normals_mark_pixels_invalid():
    rgb, depth = _ok_arrays()
    depth[0, 0] = np.nan
    depth[1, 1] = -1.0
    depth[2, 2] = 0.0
    depth[3, 3] = np.inf
    normals = np.zeros((H, W, 3), np.float32)
    normals[..., 2] = -2.0
    normals[5, 5] = np.nan
    view = view_from_request(SegmentRequest(rgb=rgb, depth_m=depth, normals=normals))
    bad = {(0, 0), (1, 1), (2, 2), (3, 3), (5, 5)}
    assert {tuple(p) for p in np.argwhere(~view.valid)} == bad
    assert np.allclose(np.linalg.norm(view.normals[view.valid], axis=-1), 1.0)


def test_normals_from_depth_match_analytic_normals_on_planes_and_boxes():
    shapes = [
        Rect((0, 0.8, 0), (1, 0, 0), (0, 0, 1), colour=(100, 100, 100)),
        Rect((0, 0, 5.0), (0.8, 0, 0.6), (0, 1, 0), colour=(150, 150, 150)),
        Box((0.0, 0.3, 3.0), (0.4, 0.3, 0.3), colour=(200, 50, 50)),
    ]
    v = render(shapes, 160, 120)
    valid = v.depth_m > 0
    n = normals_from_depth(v.depth_m, v.K, valid)
    inst = v.instance
    interior = np.zeros_like(valid)
    interior[2:-2, 2:-2] = True
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            interior &= np.roll(np.roll(inst, dy, 0), dx, 1) == inst
    cos = (n[interior] * v.normals[interior]).sum(-1)
    assert interior.sum() > 5000
    assert np.percentile(cos, 1) > 0.999


def test_view_from_request_derives_normals_with_the_camera():
    v = render([Rect((0, 0, 3.0), (1, 0, 0), (0, 1, 0), colour=(90, 90, 90))], W, H)
    view = view_from_request(SegmentRequest(rgb=v.rgb, depth_m=v.depth_m, camera=_camera()))
    assert view.normals is not None and view.valid.all()
    assert np.allclose(view.normals[view.valid], [0, 0, -1], atol=1e-3)
    no_cam = view_from_request(SegmentRequest(rgb=v.rgb, depth_m=v.depth_m))
    assert no_cam.normals is None and no_cam.K is None
