"""Tests of splat-to-scan alignment on synthetic rooms with known similarity transforms and on the real E57 scan."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from asbuilt.core.align import Similarity, align_splat_to_cloud, anchors_transform, umeyama
from asbuilt.core.errors import InputError
from asbuilt.core.messages import AlignResult, AnchorPair
from asbuilt.core.scene import read_cloud
from asbuilt.core.testing import DATA_DIR

PUMP = DATA_DIR / "pye57_pumpA" / "pumpAVisualReferenceImage.e57"


def _plane(rng, origin, u, v, density):
    n = int(density * np.linalg.norm(u) * np.linalg.norm(v)) + 1
    a, b = rng.uniform(0, 1, (2, n))
    return np.asarray(origin, float) + a[:, None] * np.asarray(u, float) + b[:, None] * np.asarray(v, float)


def _box(rng, lo, hi, density):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = hi - lo
    faces = []
    for ax in range(3):
        o1, o2 = [i for i in range(3) if i != ax]
        u, v = np.zeros(3), np.zeros(3)
        u[o1], v[o2] = d[o1], d[o2]
        for side in (lo[ax], hi[ax]):
            o = lo.copy()
            o[ax] = side
            faces.append(_plane(rng, o, u, v, density))
    return np.concatenate(faces)


def _pipe(rng, p0, p1, radius, density):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = np.linalg.norm(p1 - p0)
    a = (p1 - p0) / length
    t = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    t /= np.linalg.norm(t)
    b = np.cross(a, t)
    n = int(density * 2 * np.pi * radius * length) + 1
    s, th = rng.uniform(0, length, n), rng.uniform(0, 2 * np.pi, n)
    return p0 + s[:, None] * a + radius * (np.cos(th)[:, None] * t + np.sin(th)[:, None] * b)


def room(rng, density: float) -> np.ndarray:
    """An 8 x 6 x 3 m room (metres): floor, three walls, three boxes and three pipes, asymmetric."""
    return np.concatenate([
        _plane(rng, [0, 0, 0], [8, 0, 0], [0, 6, 0], density),
        _plane(rng, [0, 0, 0], [8, 0, 0], [0, 0, 3], density),
        _plane(rng, [0, 0, 0], [0, 6, 0], [0, 0, 3], density),
        _plane(rng, [8, 0, 0], [0, 6, 0], [0, 0, 3], density),
        _box(rng, [1, 1, 0], [2.2, 1.8, 0.9], density),
        _box(rng, [5, 3.5, 0], [5.6, 5.5, 2.0], density),
        _box(rng, [3, 0, 0], [3.8, 0.5, 1.2], density),
        _pipe(rng, [0.3, 0.2, 2.5], [7.5, 0.2, 2.5], 0.08, density),
        _pipe(rng, [6.5, 0.2, 2.5], [6.5, 5.0, 2.5], 0.06, density),
        _pipe(rng, [2.0, 4.0, 0.0], [2.0, 4.0, 2.8], 0.15, density),
    ])


def _random_similarity(rng) -> Similarity:
    """A splat frame: any rotation, scale 0.3-3, translation within 5 units."""
    rot = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    return Similarity(float(np.exp(rng.uniform(np.log(0.3), np.log(3.0)))), rot, rng.uniform(-5, 5, 3))


def _site(seed: int):
    """(splat_xyz, cloud_xyz, splat->cloud truth): scan with 5 mm noise, shadows and its far end missing;
    splat centres sampled independently with 1 cm noise and floaters, in a random similarity frame."""
    rng = np.random.default_rng(seed)
    cloud = room(rng, 150.0)
    cloud += rng.normal(0, 0.005, cloud.shape)
    cloud = cloud[cloud[:, 0] < 6.5]
    for centre in rng.uniform([0, 0, 0], [8, 6, 3], (6, 3)):
        cloud = cloud[np.linalg.norm(cloud - centre, axis=1) > 0.6]
    world = room(rng, 100.0)
    world += rng.normal(0, 0.01, world.shape)
    world = np.concatenate([world, rng.uniform([-1, -1, -1], [9, 7, 4], (1500, 3))])
    frame = _random_similarity(rng)  # splat = frame(world)
    splat = frame.apply(world)
    truth = Similarity(1 / frame.scale, frame.rotation.T, -frame.rotation.T @ frame.translation / frame.scale)
    return splat, cloud, truth, world


def _check(result: AlignResult, truth: Similarity, *, rot_deg=0.5, scale_rel=0.005, trans=0.02) -> None:
    rot = np.array(result.rotation)
    angle = np.degrees(np.arccos(np.clip((np.trace(rot.T @ truth.rotation) - 1) / 2, -1, 1)))
    assert angle < rot_deg, f"rotation off by {angle:.3f} deg"
    assert abs(result.scale / truth.scale - 1) < scale_rel, f"scale {result.scale} vs {truth.scale}"
    off = np.linalg.norm(np.array(result.translation) - truth.translation)
    assert off < trans, f"translation off by {off:.4f}"
    np.testing.assert_allclose(np.array(result.matrix)[:3, :3], result.scale * rot, atol=1e-9)
    np.testing.assert_allclose(np.array(result.matrix)[:3, 3], result.translation, atol=1e-12)


def test_umeyama_recovers_exact_similarity():
    rng = np.random.default_rng(1)
    truth = _random_similarity(rng)
    src = rng.normal(size=(40, 3))
    est = umeyama(src, truth.apply(src))
    np.testing.assert_allclose(est.matrix, truth.matrix, atol=1e-9)
    assert np.linalg.det(est.rotation) > 0


def test_anchor_validation():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(4, 3))
    with pytest.raises(InputError, match="at least 3"):
        anchors_transform([(pts[0], pts[0]), (pts[1], pts[1])])
    line = np.outer(np.arange(4.0), [1.0, 2.0, 0.5])
    with pytest.raises(InputError, match="collinear"):
        anchors_transform(list(zip(line, line * 2)))
    with pytest.raises(InputError, match="coincide"):
        anchors_transform([(pts[0], pts[0])] * 3)
    bad = pts * 3
    bad[3] += [10.0, -8.0, 5.0]
    with pytest.raises(InputError, match="inconsistent"):
        anchors_transform(list(zip(pts, bad)))
    with pytest.raises(InputError, match="3 coordinates"):
        anchors_transform([([0, 0], [0, 0, 0])] * 3)
    sim, rmse = anchors_transform([AnchorPair(splat=tuple(p), cloud=tuple(2 * p + 1)) for p in pts])
    assert abs(sim.scale - 2) < 1e-9 and rmse < 1e-9


def test_anchors_then_icp_on_noisy_partial_room():
    splat, cloud, truth, world = _site(seed=11)
    rng = np.random.default_rng(5)
    picks = rng.choice(len(world) - 1500, 4, replace=False)
    anchors = [(splat[i], world[i] + rng.normal(0, 0.03, 3)) for i in picks]  # 3 cm clicking error
    coarse = align_splat_to_cloud(splat, cloud, anchors, refine=False)
    assert coarse.method == "anchors"
    result = align_splat_to_cloud(splat, cloud, anchors)
    assert result.method == "anchors+icp"
    _check(result, truth)
    assert result.fitness > 0.5 and result.rmse < 0.05
    assert result.fitness >= coarse.fitness


def test_automatic_alignment_on_noisy_partial_room():
    splat, cloud, truth, _ = _site(seed=23)
    result = align_splat_to_cloud(splat, cloud)
    assert result.method == "auto+icp"
    _check(result, truth)
    assert result.fitness > 0.5


def test_real_e57_scan_against_transformed_noisy_partial_subsample():
    cloud = read_cloud(PUMP).valid_xyz
    rng = np.random.default_rng(7)
    frame = _random_similarity(rng)
    part = cloud[rng.choice(len(cloud), len(cloud) // 4, replace=False)]
    part = part[part[:, 0] < np.percentile(part[:, 0], 75)]  # the splat misses a quarter of the room
    splat = frame.apply(part + rng.normal(0, 0.005, part.shape))
    truth = Similarity(1 / frame.scale, frame.rotation.T, -frame.rotation.T @ frame.translation / frame.scale)
    result = align_splat_to_cloud(splat, cloud)
    _check(result, truth)
    assert result.fitness > 0.9


def test_unrelated_geometry_fails_with_a_clear_error():
    rng = np.random.default_rng(3)
    cloud = room(rng, 30.0)
    blob = rng.uniform(-1, 1, size=(2000, 3))  # a volume of noise: no surfaces to match
    with pytest.raises(InputError, match="did not converge"):
        align_splat_to_cloud(blob, cloud)


def test_bad_point_arrays():
    rng = np.random.default_rng(4)
    cloud = room(rng, 20.0)
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        align_splat_to_cloud(np.zeros((10, 2)), cloud)
    with pytest.raises(InputError, match="at least"):
        align_splat_to_cloud(np.full((500, 3), np.nan), cloud)
    with pytest.raises(InputError, match="span no volume"):
        align_splat_to_cloud(np.ones((500, 3)), cloud)
    with pytest.raises(InputError, match="voxel"):
        align_splat_to_cloud(cloud, cloud, voxel=-1.0)
