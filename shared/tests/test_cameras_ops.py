"""Camera operations: aiming, initial looks, focus, orbit, pan, projection, visibility and back-projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asbuilt.core import cameras
from asbuilt.core.errors import InputError
from asbuilt.core.messages import Camera


def test_intrinsics_field_of_view():
    K = cameras.intrinsics(640, 480, 90.0)
    assert K[0, 0] == pytest.approx(320.0) and K[1, 1] == pytest.approx(320.0)
    assert (K[0, 2], K[1, 2]) == (320.0, 240.0)
    with pytest.raises(InputError):
        cameras.intrinsics(640, 480, 180.0)


def test_look_at_centres_target_and_keeps_up():
    cam = cameras.look_at((1, 2, 3), (4, -1, 2), (0, 0, 1), 200, 100, 60)
    assert isinstance(cam, Camera)
    uv, z = cameras.project(cam, np.array([[4, -1, 2], [4, -1, 3]]))
    np.testing.assert_allclose(uv[0], [100, 50], atol=1e-9)
    assert z[0] == pytest.approx(np.linalg.norm([3, -3, -1]))
    assert uv[1, 1] < 50  # a point above the target is higher in the image (smaller v)
    np.testing.assert_allclose(cam.position, [1, 2, 3], atol=1e-12)
    with pytest.raises(InputError):
        cameras.look_at((0, 0, 0), (0, 0, 0))


def test_look_at_straight_down_is_valid():
    cam = cameras.look_at((0, 0, 5), (0, 0, 0), (0, 0, 1), 32, 32, 60)
    uv, _ = cameras.project(cam, np.zeros((1, 3)))
    np.testing.assert_allclose(uv[0], [16, 16], atol=1e-9)


def test_initial_looks_interior_cover_the_walls():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([8.0, 5.0, 3.0])
    cams = cameras.initial_looks(lo, hi, 320, 240, 80.0, n=5)
    assert len(cams) == 5
    for c in cams:
        assert ((c.position > lo) & (c.position < hi)).all()
    # Points on all four walls at mid height, away from corners: each seen by some camera.
    rng = np.random.default_rng(0)
    t = rng.uniform(0.15, 0.85, 200)
    zc = rng.uniform(1.0, 2.0, 200)
    walls = np.concatenate([
        np.stack([t * 8, np.zeros(200), zc], 1), np.stack([t * 8, np.full(200, 5.0), zc], 1),
        np.stack([np.zeros(200), t * 5, zc], 1), np.stack([np.full(200, 8.0), t * 5, zc], 1),
    ])
    seen = np.zeros(len(walls), bool)
    for c in cams:
        seen |= cameras.in_frustum(c, walls)
    assert seen.mean() > 0.95
    # The overview looks at the box centre.
    uv, _ = cameras.project(cams[0], (0.5 * (lo + hi))[None])
    np.testing.assert_allclose(uv[0], [160, 120], atol=1e-6)


def test_initial_looks_exterior_see_the_whole_box():
    lo, hi = np.array([-1.0, -0.5, 0.0]), np.array([1.0, 0.5, 0.4])
    cams = cameras.initial_looks(lo, hi, 160, 120, 60.0, n=4, mode="exterior")
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for c in cams:
        assert cameras.in_frustum(c, corners).all()
    with pytest.raises(InputError):
        cameras.initial_looks(hi, lo)


def test_focus_moves_closer_until_target_spans_pixels():
    cam = cameras.look_at((0, 0, 1.5), (5, 1, 1.5), (0, 0, 1), 640, 480, 60)
    target, r = np.array([4.0, 3.0, 2.5]), 0.05
    near = cameras.focus(cam, target, r, pixels=200)
    uv, z = cameras.project(near, target[None])
    np.testing.assert_allclose(uv[0], [320, 240], atol=1e-6)
    f = near.K_array[0, 0]
    assert 2 * r * f / z[0] == pytest.approx(200, rel=1e-9)
    assert z[0] < np.linalg.norm(target - cam.position)
    # The new position lies on the line from the old camera to the target.
    d_old = (target - cam.position) / np.linalg.norm(target - cam.position)
    d_new = (target - near.position) / np.linalg.norm(target - near.position)
    np.testing.assert_allclose(d_new, d_old, atol=1e-9)
    assert near.K == cam.K and (near.width, near.height) == (640, 480)
    # Up stays up: a point above the target is higher in the image.
    uv2, _ = cameras.project(near, (target + [0, 0, 0.01])[None])
    assert uv2[0, 1] < 240


def test_orbit_keeps_distance_and_aim():
    c = np.array([1.0, 1.0, 1.0])
    cam = cameras.look_at((4, 1, 2), c, (0, 0, 1), 100, 80, 50)
    rot = cameras.orbit(cam, c, 90.0, (0, 0, 1))
    assert np.linalg.norm(rot.position - c) == pytest.approx(np.linalg.norm(cam.position - c))
    np.testing.assert_allclose(rot.position, [1, 4, 2], atol=1e-9)
    uv, _ = cameras.project(rot, c[None])
    np.testing.assert_allclose(uv[0], [50, 40], atol=1e-6)
    a, b = cam.position - c, rot.position - c
    assert math.degrees(math.acos(np.dot(a[:2], b[:2]) / np.linalg.norm(a[:2]) / np.linalg.norm(b[:2]))) == pytest.approx(90)
    back = cameras.orbit(rot, c, -90.0, (0, 0, 1))
    np.testing.assert_allclose(back.world_to_camera_array, cam.world_to_camera_array, atol=1e-9)


def test_pan_translates_without_turning():
    cam = cameras.look_at((0, 0, 1), (3, 0, 1), (0, 0, 1), 64, 48, 60)
    moved = cameras.pan(cam, (0, 2, 0), 1.5)
    np.testing.assert_allclose(moved.position, [0, 1.5, 1], atol=1e-12)
    np.testing.assert_allclose(moved.world_from_camera[:3, :3], cam.world_from_camera[:3, :3], atol=1e-12)
    with pytest.raises(InputError):
        cameras.pan(cam, (0, 0, 0), 1.0)


def test_project_in_frustum_and_behind():
    cam = cameras.look_at((0, 0, 0), (0, 0, 1), (0, -1, 0), 100, 50, 90)
    pts = np.array([[0, 0, 2], [0, 0, -2], [10, 0, 1], [0.99, 0.49, 1.0]])
    uv, z = cameras.project(cam, pts)
    assert np.isnan(uv[1]).all() and z[1] < 0
    np.testing.assert_array_equal(cameras.in_frustum(cam, pts), [True, False, False, True])
    with pytest.raises(InputError):
        cameras.project(cam, np.zeros((3, 2)))


def test_visible_respects_depth_map():
    cam = cameras.look_at((0, 0, 0), (0, 0, 1), (0, -1, 0), 20, 20, 60)
    depth = np.full((20, 20), 3.0)
    depth[:, :10] = 0.0  # left half: nothing rendered there
    pts = np.array([[0.3, 0, 2.0], [0.3, 0, 5.0], [-0.3, 0, 5.0], [0.3, 0, 3.04], [0, 0, -1]])
    np.testing.assert_array_equal(cameras.visible(cam, pts, depth, tol=0.05), [True, False, True, True, False])


def test_backproject_round_trips_through_project():
    cam = cameras.look_at((1, 2, 1.5), (4, 0, 1), (0, 0, 1), 32, 24, 70)
    rng = np.random.default_rng(1)
    depth = rng.uniform(1, 5, (24, 32))
    mask = rng.random((24, 32)) > 0.3
    depth[0, 0] = np.nan
    pts = cameras.backproject(cam, depth, mask)
    keep = mask & np.isfinite(depth)
    assert pts.shape == (keep.sum(), 3)
    uv, z = cameras.project(cam, pts)
    rows, cols = np.nonzero(keep)
    np.testing.assert_allclose(uv, np.stack([cols + 0.5, rows + 0.5], 1), atol=1e-8)
    np.testing.assert_allclose(z, depth[keep], rtol=1e-12)
    with pytest.raises(InputError):
        cameras.backproject(cam, depth[:10])


def test_backproject_plane_lands_on_plane():
    cam = cameras.look_at((0, 0, 0), (5, 0, 0), (0, 0, 1), 40, 30, 60)
    # Depth of the plane x = 5 along the optical axis (+x) is 5 at every pixel.
    pts = cameras.backproject(cam, np.full((30, 40), 5.0))
    np.testing.assert_allclose(pts[:, 0], 5.0, atol=1e-9)
