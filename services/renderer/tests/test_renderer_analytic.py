"""Analytic cases of the torch_cpu rasteriser: one Gaussian's footprint, a plane's depth, culling, background."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.renderer import torch_cpu
from asbuilt.renderer.gaussians import Gaussians


def _one(mean, scale, opacity, colour=(0.7, 0.2, 0.1)):
    sh = np.zeros((1, 1, 3), np.float32)
    sh[0, 0] = (np.asarray(colour) - 0.5) / torch_cpu.SH_C0
    return Gaussians.from_arrays(np.array([mean], np.float32), np.array([[1, 0, 0, 0]], np.float32),
                                 np.full((1, 3), scale, np.float32), np.array([opacity], np.float32), sh, 0)


def test_isotropic_gaussian_peak_and_falloff(make_camera):
    cam = make_camera(64, 48, f=50.0)
    z, s, o = 2.0, 0.04, 0.8
    # Put the centre exactly on the centre of pixel (row 20, column 40).
    u, v = 40.5, 20.5
    mean = ((u - 32.0) * z / 50.0, (v - 24.0) * z / 50.0, z)
    frame = torch_cpu.render(_one(mean, s, o), cam)
    peak = np.unravel_index(np.argmax(frame.alpha), frame.alpha.shape)
    assert peak == (20, 40)
    assert frame.alpha[20, 40] == pytest.approx(o, abs=1e-5)
    # Falloff: alpha = o * exp(-0.5 d^T Sigma^-1 d) with the EWA covariance J (s^2 I) J^T + 0.3 I.
    x, y = mean[0], mean[1]
    J = np.array([[50.0 / z, 0, -50.0 * x / z**2], [0, 50.0 / z, -50.0 * y / z**2]])
    cov = J @ (s * s * np.eye(3)) @ J.T + 0.3 * np.eye(2)
    inv = np.linalg.inv(cov)
    rows, cols = np.mgrid[0:48, 0:64]
    d = np.stack([cols + 0.5 - u, rows + 0.5 - v], -1)
    expected = o * np.exp(-0.5 * np.einsum("hwi,ij,hwj->hw", d, inv, d))
    expected[expected < 1 / 255] = 0.0
    np.testing.assert_allclose(frame.alpha, expected, atol=2e-5)
    # Colour is premultiplied by alpha over a black background; depth is the centre's z wherever alpha > 0.
    np.testing.assert_allclose(frame.rgb[20, 40], np.array([0.7, 0.2, 0.1]) * o, atol=1e-5)
    np.testing.assert_allclose(frame.depth_m[frame.alpha > 0], z, rtol=1e-6)
    assert (frame.max_weight_id[frame.alpha > 0] == 0).all()
    assert (frame.max_weight_id[frame.alpha == 0] == -1).all()


def test_plane_of_gaussians_gives_plane_depth(make_camera):
    from asbuilt.core.cameras import look_at

    # A 4 x 4 m wall at world x = 5, seen from the origin along +x; flat Gaussians on a 5 cm grid.
    ys, zs = np.meshgrid(np.arange(-2, 2, 0.05), np.arange(-2, 2, 0.05))
    n = ys.size
    means = np.stack([np.full(n, 5.0), ys.ravel(), zs.ravel()], 1)
    scales = np.tile([0.002, 0.04, 0.04], (n, 1))
    g = Gaussians.from_arrays(means, np.tile([1, 0, 0, 0], (n, 1)), scales, np.full(n, 0.9),
                              np.zeros((n, 1, 3)), 0)
    cam = look_at((0, 0, 0), (5, 0, 0), (0, 0, 1), 64, 48, 30.0)
    frame = torch_cpu.render(g, cam)
    assert (frame.alpha > 0.99).all()
    np.testing.assert_allclose(frame.depth_m, 5.0, rtol=1e-5)
    # A tilted view: depth along the optical axis of a plane x = 5 is 5 / cos(angle to the normal) at the centre.
    # Each Gaussian contributes its centre's z and nearer ones weigh more (front to back), hence 1 %, not exact.
    cam2 = look_at((0, 0, 0), (5, 5 * np.tan(np.radians(20)), 0), (0, 0, 1), 64, 48, 20.0)
    f2 = torch_cpu.render(g, cam2)
    centre_depth = f2.depth_m[23:25, 31:33].mean()
    assert centre_depth == pytest.approx(5.0 / np.cos(np.radians(20)), rel=1e-2)
    assert centre_depth < 5.0 / np.cos(np.radians(20))


def test_culling_behind_near_and_off_screen(make_camera):
    cam = make_camera(32, 32, f=30.0, background=(0.1, 0.4, 0.9))
    for mean in [(0.0, 0.0, -2.0), (0.0, 0.0, 0.005), (50.0, 0.0, 2.0), (0.0, -40.0, 2.0)]:
        frame = torch_cpu.render(_one(mean, 0.05, 0.9), cam)
        assert frame.alpha.max() == 0.0, mean
        np.testing.assert_allclose(frame.rgb, np.broadcast_to([0.1, 0.4, 0.9], (32, 32, 3)), atol=1e-7)
        assert (frame.max_weight_id == -1).all()
        assert (frame.depth_m == 0).all()


def test_front_gaussian_occludes_and_transmittance_stops(make_camera):
    cam = make_camera(32, 32, f=30.0)
    # Nearly opaque Gaussians stacked in front: after the first, T ~ 2e-3; the second would bring it below 1e-4,
    # so it is not added and the pixel stops - nothing behind (the white one at z = 3) contributes.
    k = 8
    means = np.array([(0.0, 0.0, 1.0 + 0.01 * i) for i in range(k)] + [(0.0, 0.0, 3.0)], np.float32)
    n = len(means)
    sh = np.zeros((n, 1, 3), np.float32)
    sh[-1, 0] = (1.0 - 0.5) / torch_cpu.SH_C0

    def gaussians(m):
        return Gaussians.from_arrays(means[:m], np.tile([1, 0, 0, 0], (m, 1)), np.full((m, 3), 0.5),
                                     np.full(m, 0.999), sh[:m], 0)

    frame = torch_cpu.render(gaussians(n), cam)
    first = torch_cpu.render(gaussians(1), cam)
    assert first.alpha[16, 16] > 0.99
    assert frame.alpha[16, 16] == pytest.approx(first.alpha[16, 16], abs=1e-7)
    np.testing.assert_allclose(frame.rgb[16, 16], first.rgb[16, 16], atol=1e-7)
    assert frame.depth_m[16, 16] == pytest.approx(1.0, abs=1e-6)
    assert frame.max_weight_id[16, 16] == 0


def test_rgb_uint8_is_rounded_composite(make_camera):
    cam = make_camera(16, 16, f=10.0, background=(1.0, 1.0, 1.0))
    frame = torch_cpu.render(_one((0, 0, 1), 0.01, 0.5), cam)
    u8 = frame.rgb_uint8()
    assert u8.dtype == np.uint8 and u8.shape == (16, 16, 3)
    np.testing.assert_array_equal(u8, np.clip(np.rint(frame.rgb * 255), 0, 255).astype(np.uint8))
    assert (u8[0, 0] == 255).all()
