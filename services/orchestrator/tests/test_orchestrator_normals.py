"""Rendered normals: per-Gaussian normals from rotation and scales, turned toward the camera, normalised per pixel;
straight-up ceiling looks over the free space of a room."""

from __future__ import annotations

import numpy as np

from asbuilt.core import cameras
from asbuilt.orchestrator.lifting import Similarity
from asbuilt.orchestrator.normals import camera_normals, gaussian_normals, pixel_normals
from asbuilt.orchestrator.planning import ceiling_looks


def _quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def test_normal_is_the_shortest_axis_after_rotation():
    q = np.stack([_quat([1, 0, 0], 0.0), _quat([1, 0, 0], np.pi / 2), _quat([0, 0, 1], np.pi / 2)])
    scales = np.array([[1.0, 1.0, 0.01], [1.0, 1.0, 0.01], [0.01, 1.0, 1.0]])
    n = gaussian_normals(q, scales)
    np.testing.assert_allclose(np.abs(n), [[0, 0, 1], [0, 1, 0], [0, 1, 0]], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)


def test_camera_normals_face_the_camera_whatever_the_stored_sign():
    cam = cameras.look_at([0, 0, 0], [0, 0, 5], up=[0, -1, 0], width=64, height=48, fov_deg=60)
    means = np.array([[0.0, 0.0, 5.0], [0.0, 0.0, 5.0], [1.0, 0.0, 4.0]])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    nc = camera_normals(normals, means, cam.world_to_camera_array)
    T = cam.world_to_camera_array
    p_cam = means @ T[:3, :3].T + T[:3, 3]
    assert (np.einsum("ij,ij->i", nc, p_cam) < 0).all()
    np.testing.assert_allclose(nc[0], nc[1])


def test_pixel_normals_unit_where_covered_zero_where_empty_or_conflicting():
    att = np.zeros((2, 2, 3), np.float32)
    alpha = np.array([[0.9, 0.1], [0.9, 0.9]], np.float32)
    att[0, 0] = [0, 0, -0.9 * 2]
    att[0, 1] = [0, 0, -0.1]
    att[1, 0] = [0.45, 0, -0.45]
    att[1, 1] = [0.05, 0, 0.0]
    n = pixel_normals(att, alpha)
    np.testing.assert_allclose(n[0, 0], [0, 0, -1], atol=1e-6)
    assert not n[0, 1].any()
    np.testing.assert_allclose(np.linalg.norm(n[1, 0]), 1.0, atol=1e-6)
    assert not n[1, 1].any()


def test_ceiling_looks_point_up_from_free_space_and_tile_the_room():
    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(0, 8, 20000), rng.uniform(0, 5, 20000), np.zeros(20000)]
    ceil = np.c_[rng.uniform(0, 8, 20000), rng.uniform(0, 5, 20000), np.full(20000, 3.0)]
    pillar = np.c_[rng.uniform(3.9, 4.1, 3000), rng.uniform(2.4, 2.6, 3000), rng.uniform(0, 3, 3000)]
    xyz = np.concatenate([floor, ceil, pillar])
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    cams, info = ceiling_looks(xyz, lo, hi, 0.0, 3.0, Similarity.identity(), 320, 240, 90.0)
    assert 4 <= len(cams) <= 12
    for cam, i in zip(cams, info):
        forward = cam.world_from_camera[:3, 2]
        np.testing.assert_allclose(forward, [0, 0, 1], atol=1e-6)
        eye = np.asarray(i["eye"])
        assert np.hypot(eye[0] - 4.0, eye[1] - 2.5) > 0.3
    eyes = np.array([i["eye"] for i in info])
    assert eyes[:, 0].max() - eyes[:, 0].min() > 4 and eyes[:, 1].max() - eyes[:, 1].min() > 1.5
    none, _ = ceiling_looks(floor, floor.min(axis=0), floor.max(axis=0) + [0, 0, 3], 0.0, 3.0,
                            Similarity.identity(), 320, 240, 90.0)
    assert none == []
