"""Primitive fits on noisy constructed planes, cylinders and compact objects recover their parameters."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.errors import InputError
from asbuilt.reasoner.primitives import fit_box, fit_cylinder, fit_plane


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b), 0, 1))))


@pytest.mark.parametrize("yaw_deg", [0.0, 23.0, 61.0])
def test_plane_with_outliers_recovers_normal_offset_and_rectangle(rng, geo, yaw_deg):
    yaw = np.radians(yaw_deg)
    u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    normal = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    center = np.array([1.0, 2.0, 1.4]) + 0.0
    pts = geo.rect(rng, center, u, [0, 0, 1], 2.0, 1.2, n=2500, noise=0.004)
    outliers = center + rng.uniform(-1.5, 1.5, (400, 3)) + 0.3 * normal
    plane = fit_plane(np.vstack([pts, outliers]), inlier_m=0.02)
    assert _angle(plane.normal, normal) < 0.5
    assert abs(plane.signed_distance(center)) < 0.005
    assert np.allclose(sorted(plane.half_extents), [1.2, 2.0], atol=0.03)
    assert _angle(plane.axes[0], u) < 1.0
    assert np.linalg.norm(plane.center - center) < 0.03
    assert 0.002 < plane.rmse < 0.006
    assert plane.inlier_ratio == pytest.approx(2500 / 2900, abs=0.03)
    assert plane.coverage > 0.9


def test_floor_plane_normal_points_up_and_holes_lower_coverage(rng, geo):
    pts = geo.rect(rng, [0, 0, 0.0], [1, 0, 0], [0, 1, 0], 2.0, 2.0, n=3000, noise=0.002)
    plane = fit_plane(pts)
    assert plane.normal[2] > 0.999 and abs(plane.offset) < 0.002
    holed = pts[~((np.abs(pts[:, 0]) < 1.2) & (np.abs(pts[:, 1]) < 1.2))]
    assert fit_plane(holed).coverage < plane.coverage - 0.2


@pytest.mark.parametrize("arc", [2 * np.pi, np.pi])
def test_cylinder_full_and_one_sided_scan_recover_axis_endpoints_radius(rng, geo, arc):
    start, end = np.array([0.5, 1.0, 2.8]), np.array([2.5, 1.6, 2.9])
    pts = geo.pipe(rng, start, end, 0.04, n=1500, arc=arc, noise=0.0015)
    outliers = rng.uniform(0, 3, (60, 3))
    cyl = fit_cylinder(np.vstack([pts, outliers]), inlier_m=0.01)
    assert _angle(cyl.axis, end - start) < 1.0
    assert cyl.radius == pytest.approx(0.04, abs=0.004)
    ends = sorted([cyl.start, cyl.end], key=lambda p: p[0])
    assert np.linalg.norm(ends[0] - start) < 0.03 and np.linalg.norm(ends[1] - end) < 0.03
    assert cyl.rmse < 0.004
    assert cyl.coverage > 0.9


def test_short_stubby_cylinder_uses_the_right_axis(rng, geo):
    pts = geo.pipe(rng, [0, 0, 0], [0, 0, 0.12], 0.1, n=800, noise=0.001)
    cyl = fit_cylinder(pts)
    assert _angle(cyl.axis, [0, 0, 1]) < 3.0
    assert cyl.radius == pytest.approx(0.1, abs=0.005)
    assert cyl.length == pytest.approx(0.12, abs=0.02)


def test_box_recovers_oriented_extents(rng):
    yaw = np.radians(30)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    local = rng.uniform(-1, 1, (2000, 3)) * [0.3, 0.15, 0.05]
    box = fit_box(local @ R.T + [1, 2, 3])
    assert np.allclose(box.center, [1, 2, 3], atol=0.01)
    assert np.allclose(sorted(box.half_extents), [0.05, 0.15, 0.3], atol=0.01)
    assert _angle(box.axes[0], R[:, 0]) < 2.0
    assert box.distance(np.array([1, 2, 3.0])) == 0.0
    assert box.distance(np.array([1, 2, 3.5])) == pytest.approx(0.45, abs=0.01)


def test_degenerate_input_gets_clear_errors():
    with pytest.raises(InputError, match="at least 3 points"):
        fit_plane(np.zeros((2, 3)))
    with pytest.raises(InputError, match="collinear"):
        fit_plane(np.outer(np.linspace(0, 1, 20), [1, 2, 3]))
    with pytest.raises(InputError, match="finite"):
        fit_cylinder(np.full((20, 3), np.nan))
    with pytest.raises(InputError, match=r"\(M, 3\)"):
        fit_box(np.zeros((5, 2)))


def test_a_plane_of_small_strewn_patches_keeps_all_its_inliers():
    """Three clusters of four coplanar points far apart: every patch is under the main-patch minimum, so none is
    a stray to drop (a site's sparse piece of a plate crashed the fit)."""
    rng = np.random.default_rng(9)
    k, per = int(rng.integers(2, 6)), int(rng.integers(2, 5))
    centres = rng.uniform(0, 4, (k, 2))
    pts = np.vstack([np.c_[c + rng.normal(0, 0.01, (per, 2)), np.zeros(per)] for c in centres])
    plane = fit_plane(pts, inlier_m=0.02, iterations=50, max_points=4000, seed=0)
    assert plane.n_points == len(pts) and np.isfinite(plane.center).all()
    assert abs(plane.normal[2]) == pytest.approx(1.0, abs=1e-6)
