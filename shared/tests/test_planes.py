"""Seeded plane RANSAC: finds the dominant plane among clutter, and gives the same answer every time."""

from __future__ import annotations

import numpy as np

from asbuilt.core.planes import ransac_plane


def test_dominant_tilted_plane_among_clutter_is_found_the_same_way_every_time():
    rng = np.random.default_rng(1)
    uv = rng.uniform(-2, 2, (3000, 2))
    normal = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0])
    u = np.cross(normal, [1, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    plane_pts = uv[:, :1] * u + uv[:, 1:] * v + 1.5 * normal + rng.normal(0, 0.003, (3000, 1)) * normal
    clutter = rng.uniform(-2, 2, (1500, 3))
    pts = np.vstack([plane_pts, clutter])
    plane, inl = ransac_plane(pts, 0.01)
    assert abs(abs(plane[:3] @ normal) - 1) < 1e-4
    assert abs(abs(plane[3]) - 1.5) < 2e-3
    assert (inl < 3000).mean() > 0.95 and len(np.intersect1d(inl, np.arange(3000))) > 0.99 * 3000
    again, inl2 = ransac_plane(pts, 0.01)
    assert np.array_equal(plane, again) and np.array_equal(inl, inl2)


def test_too_few_points_have_no_inliers():
    _, inl = ransac_plane(np.zeros((2, 3)), 0.01)
    assert len(inl) == 0
