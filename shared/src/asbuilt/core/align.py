"""Splat-to-scan alignment: similarity transform (scale, rotation, translation) from anchors or automatically,
refined by robust ICP with a scale term.

Model: x_cloud = s · R · x_splat + t. Coarse: Umeyama least squares on >= 3 anchor pairs; without anchors, a
scale hypothesis from robust spreads and principal extents, then rotation candidates from the 24 pairings of
the dominant-surface frames (floor / wall orientations) with translation by FFT occupancy correlation, plus
FPFH + RANSAC (Open3D); each candidate is screened by a short refinement and scored by fitness x cover, and
other scale hypotheses are tried only when no candidate scores well. Fine: coarse-to-fine (voxel halving)
Gauss-Newton point-to-plane with scale, Tukey weights and correspondences in both directions.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from asbuilt.core.errors import AlignmentError, InputError
from asbuilt.core.messages.render import AlignResult, AnchorPair

_LOG = logging.getLogger(__name__)
MIN_POINTS = 50
DEFAULT_MIN_FITNESS = 0.3
MAX_FINE_POINTS = 20_000
MAX_COARSE_POINTS = 20_000
MAX_ICP_POINTS = 8_000
_SCALE_FACTORS = (1.0, 0.8, 1.25)


@dataclass(frozen=True)
class Similarity:
    """x' = scale · rotation (3, 3) · x + translation (3,)."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) float64 homogeneous matrix of the transform."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    @staticmethod
    def from_matrix(m: np.ndarray) -> "Similarity":
        """Split a (4, 4) similarity matrix into scale, rotation and translation."""
        a = np.asarray(m, dtype=np.float64)[:3, :3]
        s = float(np.cbrt(np.linalg.det(a)))
        u, _, vt = np.linalg.svd(a / s)
        r = u @ vt
        return Similarity(s, r, np.asarray(m, dtype=np.float64)[:3, 3].copy())

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Transform (N, 3) points."""
        return self.scale * (np.asarray(x, dtype=np.float64) @ self.rotation.T) + self.translation


def umeyama(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> Similarity:
    """Least-squares similarity mapping src (N, 3) onto dst (N, 3) (Umeyama 1991), optional weights (N,)."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    r = u @ sign @ vt
    var_s = float(w @ (xs**2).sum(axis=1))
    s = float(np.trace(np.diag(d) @ sign) / var_s)
    return Similarity(s, r, mu_d - s * r @ mu_s)


def _anchor_arrays(anchors) -> tuple[np.ndarray, np.ndarray]:
    src, dst = [], []
    for i, a in enumerate(anchors):
        if isinstance(a, AnchorPair):
            p, q = a.splat, a.cloud
        elif isinstance(a, dict):
            p, q = a.get("splat"), a.get("cloud")
        else:
            try:
                p, q = a
            except (TypeError, ValueError) as exc:
                raise InputError(f"anchor pair {i} must be (splat_xyz, cloud_xyz)") from exc
        try:
            p_arr, q_arr = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"anchor pair {i} holds a non-numeric coordinate") from exc
        if p_arr.shape != (3,) or q_arr.shape != (3,):
            raise InputError(f"anchor pair {i}: each point needs 3 coordinates")
        if not (np.isfinite(p_arr).all() and np.isfinite(q_arr).all()):
            raise InputError(f"anchor pair {i} has a non-finite coordinate")
        src.append(p_arr)
        dst.append(q_arr)
    return np.array(src).reshape(-1, 3), np.array(dst).reshape(-1, 3)


def anchors_transform(anchors) -> tuple[Similarity, float]:
    """Similarity from >= 3 non-collinear anchor pairs and its anchor RMSE (cloud units); InputError when
    there are too few, they are degenerate, or they disagree with any similarity transform."""
    src, dst = _anchor_arrays(anchors)
    if len(src) < 3:
        raise InputError(f"alignment needs at least 3 anchor pairs, got {len(src)}")
    for name, pts in (("splat", src), ("cloud", dst)):
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if sv[0] < 1e-9:
            raise AlignmentError(f"anchor pairs are degenerate: all {name} points coincide")
        if sv[1] / sv[0] < 1e-3:
            raise AlignmentError(f"anchor pairs are degenerate: the {name} points are collinear")
    sim = umeyama(src, dst)
    resid = np.linalg.norm(sim.apply(src) - dst, axis=1)
    rmse = float(np.sqrt(np.mean(resid**2)))
    spread = float(np.sqrt(np.mean(np.sum((dst - dst.mean(axis=0)) ** 2, axis=1))))
    if rmse > 0.1 * spread:
        worst = int(np.argmax(resid))
        raise AlignmentError(f"anchor pairs are inconsistent: residual RMSE {rmse:.3g} is more than 10% of their "
                         f"spread {spread:.3g} (worst pair {worst}, off by {resid[worst]:.3g})")
    return sim, rmse


def _clean(name: str, xyz) -> np.ndarray:
    arr = np.asarray(xyz, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} points must have shape (N, 3), got {arr.shape}")
    arr = arr[np.isfinite(arr).all(axis=1)]
    if len(arr) < MIN_POINTS:
        raise InputError(f"{name} has {len(arr)} finite points; alignment needs at least {MIN_POINTS}")
    return arr


def _robust_extent(xyz: np.ndarray) -> np.ndarray:
    """(3,) 2nd-98th percentile extents along the principal axes (metres or scene units)."""
    centred = xyz - np.median(xyz, axis=0)
    sample = centred[:: max(1, len(centred) // 50_000)]
    _, _, vt = np.linalg.svd(sample - sample.mean(axis=0), full_matrices=False)
    proj = sample @ vt.T
    return np.percentile(proj, 98, axis=0) - np.percentile(proj, 2, axis=0)


def _robust_spread(xyz: np.ndarray) -> float:
    """Median distance to the median point, a floater-tolerant size."""
    sample = xyz[:: max(1, len(xyz) // 50_000)]
    return float(np.median(np.linalg.norm(sample - np.median(sample, axis=0), axis=1)))


def _pcd(xyz: np.ndarray):
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(xyz, dtype=np.float64)))


def _down(xyz: np.ndarray, voxel: float, cap: int) -> tuple[np.ndarray, float]:
    """Voxel-downsample to at most about `cap` points (the voxel grows when needed); returns points, voxel."""
    pts = np.asarray(_pcd(xyz).voxel_down_sample(voxel).points)
    while len(pts) > cap:
        voxel *= math.sqrt(len(pts) / cap) * 1.05
        pts = np.asarray(_pcd(xyz).voxel_down_sample(voxel).points)
    return pts, voxel


def _fpfh(xyz: np.ndarray, voxel: float):
    import open3d as o3d

    pcd = _pcd(xyz)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    feat = o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5.0 * voxel, max_nn=100))
    return pcd, feat


def _fitness(src_xyz: np.ndarray, tree, threshold: float) -> tuple[float, float]:
    """Share of src points (N, 3) with a target point within `threshold`, and the RMSE of those distances."""
    d, _ = tree.query(src_xyz, k=1, distance_upper_bound=threshold)
    ok = np.isfinite(d)
    if not ok.any():
        return 0.0, float("inf")
    return float(ok.mean()), float(np.sqrt(np.mean(d[ok] ** 2)))


def _icp_rigid(src: np.ndarray, dst_pcd, init: np.ndarray, max_dist: float, iters: int) -> np.ndarray:
    """Point-to-point ICP keeping the scale of `init` (4, 4); src (N, 3) in splat units."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    s = float(np.cbrt(np.linalg.det(init[:3, :3])))
    rigid_init = init @ np.diag([1 / s, 1 / s, 1 / s, 1.0])
    res = reg.registration_icp(
        _pcd(src * s), dst_pcd, max_dist, rigid_init,
        reg.TransformationEstimationPointToPoint(with_scaling=False),
        reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=iters))
    return np.asarray(res.transformation) @ np.diag([s, s, s, 1.0])


def _point_to_plane_scaled(src: np.ndarray, level: "_Level", init: np.ndarray, max_dist: float,
                           scale_bounds: tuple[float, float], iters: int = 20) -> np.ndarray:
    """Gauss-Newton point-to-plane similarity refinement with Tukey weights; src (N, 3) splat units, the
    target level's points with unit normals. Correspondences run both ways (each moved splat point to its
    nearest cloud point, each cloud point to its nearest moved splat point), so the scale is not pulled
    down by unmatched parts; the scale stays inside `scale_bounds`. Returns the (4, 4) matrix."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    if len(src) > MAX_ICP_POINTS:
        src = src[rng.choice(len(src), MAX_ICP_POINTS, replace=False)]
    rev = np.arange(len(level.xyz))
    if len(rev) > MAX_ICP_POINTS:
        rev = rng.choice(len(rev), MAX_ICP_POINTS, replace=False)
    rev_xyz, rev_normals = level.xyz[rev], level.normals[rev]
    m = init.copy()
    for _ in range(iters):
        x = src @ m[:3, :3].T + m[:3, 3]
        d, idx = level.tree.query(x, k=1, distance_upper_bound=max_dist)
        ok = np.isfinite(d)
        d_rev, idx_rev = cKDTree(x).query(rev_xyz, k=1, distance_upper_bound=max_dist)
        ok_rev = np.isfinite(d_rev)
        if ok.sum() < 20:
            break
        xk = np.concatenate([x[ok], x[idx_rev[ok_rev]]])
        q = np.concatenate([level.xyz[idx[ok]], rev_xyz[ok_rev]])
        n = np.concatenate([level.normals[idx[ok]], rev_normals[ok_rev]])
        c0 = xk.mean(axis=0)
        xc = xk - c0
        r = np.einsum("ij,ij->i", n, xk - q)
        mad = np.median(np.abs(r)) * 1.4826
        c = max(4.685 * mad, 1e-6 * max_dist)
        w = np.where(np.abs(r) < c, (1 - (r / c) ** 2) ** 2, 0.0)
        jac = np.hstack([np.einsum("ij,ij->i", n, xc)[:, None], np.cross(xc, n), n])
        jw = jac * w[:, None]
        h = jw.T @ jac + 1e-12 * np.eye(7)
        delta = -np.linalg.solve(h, jw.T @ r)
        ds, omega, dt = float(np.clip(delta[0], -0.02, 0.02)), delta[1:4], delta[4:7]
        s_now = float(np.cbrt(np.linalg.det(m[:3, :3])))
        s_new = float(np.clip(s_now * (1.0 + ds), *scale_bounds))
        ds = s_new / s_now - 1.0
        angle = float(np.linalg.norm(omega))
        rot = _rodrigues(omega / angle, angle) if angle > 0 else np.eye(3)
        step = np.eye(4)
        step[:3, :3] = (1.0 + ds) * rot
        step[:3, 3] = c0 + dt - (1.0 + ds) * rot @ c0
        m = step @ m
        if abs(ds) < 1e-5 and angle < 1e-5 and np.linalg.norm(dt) < 1e-4 * max_dist:
            break
    return m


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


@dataclass
class _Level:
    """One target level of the voxel schedule: points (M, 3), unit normals (M, 3), KD-tree, voxel size."""

    xyz: np.ndarray
    normals: np.ndarray
    tree: object
    voxel: float


def _levels(dst: np.ndarray, coarse_voxel: float, fine_voxel: float) -> list[_Level]:
    """Target levels from coarse to fine; the voxel halves each level and ends at `fine_voxel`."""
    from scipy.spatial import cKDTree

    sizes = []
    v = coarse_voxel
    while v > fine_voxel * 1.5:
        sizes.append(v)
        v /= 2.0
    sizes.append(fine_voxel)
    out = []
    for v in sizes:
        xyz, v_used = _down(dst, v, MAX_FINE_POINTS)
        out.append(_Level(xyz, _normals(xyz, v_used), cKDTree(xyz), v_used))
    return out


def _normals(xyz: np.ndarray, voxel: float) -> np.ndarray:
    import open3d as o3d

    pcd = _pcd(xyz)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3.0 * voxel, max_nn=30))
    return np.asarray(pcd.normals)


def _refine(src: np.ndarray, levels: list[_Level], m: np.ndarray, scale_bounds: tuple[float, float],
            iters: int = 20) -> np.ndarray:
    """Coarse-to-fine robust point-to-plane ICP with a scale term over the target levels."""
    for lvl in levels:
        sim = Similarity.from_matrix(m)
        src_cloud, _ = _down(sim.apply(src), lvl.voxel, MAX_FINE_POINTS)
        src_lvl = (src_cloud - sim.translation) @ sim.rotation / sim.scale
        m = _point_to_plane_scaled(src_lvl, lvl, m, 3.0 * lvl.voxel, scale_bounds, iters)
    return m


def scale_hypotheses(src: np.ndarray, dst: np.ndarray) -> list[float]:
    """Candidate splat -> cloud scales, best guess first: the geometric mean of the ratios of robust spreads
    and of principal extents, then that value times 0.8 and 1.25."""
    ext_s, ext_d = _robust_extent(src), _robust_extent(dst)
    ratios = [_robust_spread(dst) / max(_robust_spread(src), 1e-12),
              float(np.linalg.norm(ext_d) / max(np.linalg.norm(ext_s), 1e-12))]
    base = float(np.exp(np.mean(np.log(ratios))))
    _LOG.debug("scale ratios %s -> base %.4g", ratios, base)
    return [base * f for f in _SCALE_FACTORS]


def _dominant_axis(normals: np.ndarray, cos_tol: float) -> np.ndarray | None:
    """Sign-free direction (3,) shared by most unit normals (N, 3) within the angle tolerance, or None."""
    if len(normals) < 10:
        return None
    sample = normals[:: max(1, len(normals) // 1500)]
    votes = (np.abs(sample @ sample.T) > cos_tol).sum(axis=1)
    seed = sample[int(np.argmax(votes))]
    members = normals[np.abs(normals @ seed) > cos_tol]
    _, vecs = np.linalg.eigh(members.T @ members)
    return vecs[:, -1]


def _frame(xyz: np.ndarray, voxel: float) -> np.ndarray:
    """(3, 3) orthonormal frame (columns) from the two dominant surface orientations (floor and walls in a
    building); principal axes when the surfaces have no dominant perpendicular pair."""
    normals = _normals(xyz, voxel)
    cos_tol = math.cos(math.radians(10))
    a1 = _dominant_axis(normals, cos_tol)
    a2 = None
    if a1 is not None:
        perp = normals[np.abs(normals @ a1) < math.sin(math.radians(10))]
        if len(perp) >= max(10, len(normals) // 20):
            a2 = _dominant_axis(perp, cos_tol)
    if a1 is None or a2 is None:
        _, _, vt = np.linalg.svd(xyz - xyz.mean(axis=0), full_matrices=False)
        return vt.T * [1, 1, np.sign(np.linalg.det(vt.T))]
    a2 = a2 - (a2 @ a1) * a1
    a2 /= np.linalg.norm(a2)
    return np.stack([a1, a2, np.cross(a1, a2)], axis=1)


def _cube_rotations() -> list[np.ndarray]:
    """The 24 proper rotations that map coordinate axes onto signed coordinate axes."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3))
            for i, (j, sg) in enumerate(zip(perm, signs)):
                m[i, j] = sg
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


def _occupancy(xyz: np.ndarray, origin: np.ndarray, cell: float, shape: tuple[int, int, int]) -> np.ndarray:
    idx = np.floor((xyz - origin) / cell).astype(np.int64)
    ok = ((idx >= 0) & (idx < np.array(shape))).all(axis=1)
    grid = np.zeros(shape, np.float32)
    grid[tuple(idx[ok].T)] = 1.0
    return grid


class _Correlator:
    """Exhaustive translation search by FFT cross-correlation of voxel occupancy against the target;
    sources must fit in a ball of `src_radius` (cloud units)."""

    def __init__(self, dst: np.ndarray, cell: float, src_radius: float):
        from scipy import fft

        self.cell = cell
        self.origin = dst.min(axis=0)
        dims = np.ceil((dst.max(axis=0) - self.origin) / cell).astype(int) + 1
        self.src_cells = int(math.ceil(2.0 * src_radius / cell)) + 2
        self.shape = tuple(int(fft.next_fast_len(int(d) + self.src_cells)) for d in dims)
        occ = _occupancy(dst, self.origin, cell, self.shape)
        self.dst_fft = fft.rfftn(np.maximum(occ, _dilate(occ)))

    def best_shift(self, src: np.ndarray) -> tuple[np.ndarray, float]:
        """Translation (3,) that lays src (N, 3, cloud units) best over the target, and the share of src
        voxels that land on (dilated) target voxels."""
        from scipy import fft

        lo = src.min(axis=0)
        occ = _occupancy(src, lo, self.cell, self.shape)
        total = float(occ.sum())
        corr = fft.irfftn(self.dst_fft * np.conj(fft.rfftn(occ)), s=self.shape)
        peak = np.unravel_index(int(np.argmax(corr)), self.shape)
        k = np.array(peak, dtype=np.float64)
        shape = np.array(self.shape)
        k = np.where(k > shape - self.src_cells, k - shape, k)
        return self.origin + k * self.cell - lo, float(corr[peak]) / max(total, 1.0)


def _dilate(occ: np.ndarray) -> np.ndarray:
    out = occ.copy()
    for ax in range(3):
        out = np.maximum(out, np.maximum(np.roll(occ, 1, axis=ax), np.roll(occ, -1, axis=ax)))
    return out


def _frame_candidates(src: np.ndarray, dst: np.ndarray, scale: float, voxel: float, keep: int
                      ) -> list[tuple[float, np.ndarray]]:
    """Coarse candidates (score, (4, 4) matrix) at one scale: the 24 axis-aligned pairings of the
    dominant-surface frames of splat and cloud, translation by FFT correlation; the best `keep` first."""
    src_down, _ = _down(src * scale, voxel, MAX_COARSE_POINTS)
    dst_down, _ = _down(dst, voxel, MAX_COARSE_POINTS)
    f_src, f_dst = _frame(src_down, voxel), _frame(dst_down, voxel)
    radius = float(np.linalg.norm(src_down - src_down.mean(axis=0), axis=1).max())
    corr = _Correlator(dst_down, voxel, radius)
    scored = []
    for cube in _cube_rotations():
        rot = f_dst @ cube @ f_src.T
        shift, score = corr.best_shift(src_down @ rot.T)
        m = np.eye(4)
        m[:3, :3] = scale * rot
        m[:3, 3] = shift
        scored.append((score, m))
    scored.sort(key=lambda c: -c[0])
    return scored[:keep]


def _ransac(src: np.ndarray, s0: float, dst_pcd, dst_feat, voxel: float) -> np.ndarray | None:
    """FPFH + RANSAC rigid registration of src (N, 3) scaled by s0; (4, 4) splat -> cloud matrix or None."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    src_down, _ = _down(src * s0, voxel, MAX_COARSE_POINTS)
    if len(src_down) < 10:
        return None
    src_pcd, src_feat = _fpfh(src_down, voxel)
    res = reg.registration_ransac_based_on_feature_matching(
        src_pcd, dst_pcd, src_feat, dst_feat, True, 1.5 * voxel,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
        reg.RANSACConvergenceCriteria(20_000, 0.99))
    m = np.asarray(res.transformation) @ np.diag([s0, s0, s0, 1.0])
    return _icp_rigid(src_down / s0, dst_pcd, m, 2.0 * voxel, 30)


def _score(src: np.ndarray, m: np.ndarray, level: _Level) -> tuple[float, float, float]:
    """Candidate score sqrt(fitness x cover) at 1.5 voxels of `level`: fitness = share of moved splat points
    near the cloud, cover = share of cloud points near the moved splat (penalises shrunk or slid solutions)."""
    from scipy.spatial import cKDTree

    moved, _ = _down(Similarity.from_matrix(m).apply(src), level.voxel, MAX_FINE_POINTS)
    fit, _ = _fitness(moved, level.tree, 1.5 * level.voxel)
    cover, _ = _fitness(level.xyz, cKDTree(moved), 1.5 * level.voxel)
    return math.sqrt(fit * cover), fit, cover


def _evaluate(src: np.ndarray, m: np.ndarray, fine: _Level) -> tuple[float, float]:
    """Fitness (share of downsampled moved splat points within 2 finest voxels of a cloud point) and RMSE
    of those inliers' point-to-plane distances to the cloud surface (cloud units)."""
    moved, _ = _down(Similarity.from_matrix(m).apply(src), fine.voxel, MAX_FINE_POINTS)
    d, idx = fine.tree.query(moved, k=1, distance_upper_bound=2.0 * fine.voxel)
    ok = np.isfinite(d)
    if not ok.any():
        return 0.0, float("inf")
    r = np.einsum("ij,ij->i", fine.normals[idx[ok]], moved[ok] - fine.xyz[idx[ok]])
    return float(ok.mean()), float(np.sqrt(np.mean(r**2)))


def align_splat_to_cloud(splat_xyz, cloud_xyz, anchors: Sequence | None = None, *, voxel: float | None = None,
                         min_fitness: float = DEFAULT_MIN_FITNESS, refine: bool = True, seed: int = 0
                         ) -> AlignResult:
    """Similarity transform taking splat centres (N, 3, scene units) onto the cloud (M, 3, metres).

    anchors: pairs (splat_xyz, cloud_xyz) (tuples, dicts or AnchorPair), >= 3 non-collinear, or None/empty for
    automatic coarse alignment. voxel: finest ICP voxel in cloud units (default: cloud extent / 250, grown so
    that at most about 20k cloud points take part). Returns AlignResult with fitness (share of voxel-downsampled
    splat points within 2 finest voxels of a cloud point) and rmse (cloud units: RMS point-to-plane distance
    of those inliers to the cloud surface).
    Raises InputError for bad input, degenerate anchors, or when fitness stays below `min_fitness`.
    """
    import open3d as o3d

    src = _clean("splat", splat_xyz)
    dst = _clean("cloud", cloud_xyz)
    use_anchors = anchors is not None and len(anchors) > 0
    anchor_sim = anchors_transform(anchors)[0] if use_anchors else None
    diag = float(np.linalg.norm(_robust_extent(dst)))
    if not diag > 0:
        raise InputError("cloud points span no volume")
    if not float(np.linalg.norm(_robust_extent(src))) > 0:
        raise InputError("splat centres span no volume")
    if voxel is not None and not (np.isfinite(voxel) and voxel > 0):
        raise InputError(f"voxel must be a positive number, got {voxel}")
    fine_voxel = float(voxel) if voxel else diag / 250.0
    fine_voxel = _down(dst, fine_voxel, MAX_FINE_POINTS)[1]
    coarse_voxel = max(diag / 40.0, 4.0 * fine_voxel)
    levels = _levels(dst, coarse_voxel, fine_voxel) if refine else _levels(dst, fine_voxel, fine_voxel)
    fine = levels[-1]

    if anchor_sim is not None:
        sim = anchor_sim
        m, method = sim.matrix, "anchors"
        if refine:
            m = _refine(src, levels, m, (sim.scale / 1.5, sim.scale * 1.5))
            method += "+icp"
        fit, rmse = _evaluate(src, m, fine)
    else:
        o3d.utility.random.seed(seed)
        dst_down, v_c = _down(dst, coarse_voxel, MAX_COARSE_POINTS)
        dst_pcd, dst_feat = _fpfh(dst_down, v_c)
        probe = levels[min(1, len(levels) - 1)]
        best = (-1.0, np.eye(4), 1.0)
        for s0 in scale_hypotheses(src, dst):
            candidates = [m for _, m in _frame_candidates(src, dst, s0, coarse_voxel, keep=4)]
            ransac = _ransac(src, s0, dst_pcd, dst_feat, v_c)
            if ransac is not None:
                candidates.insert(1, ransac)
            for m in candidates:
                if refine:
                    m = _refine(src, levels[:2], m, (s0 / 1.35, s0 * 1.35), iters=8)
                score, fit, cover = _score(src, m, probe)
                _LOG.debug("candidate at scale %.4g: score %.3f (fitness %.3f, cover %.3f)", s0, score, fit, cover)
                if score > best[0]:
                    best = (score, m, s0)
            if best[0] >= 0.5:
                break
        score, m, s0 = best
        if refine:
            m = _refine(src, levels, m, (s0 / 1.35, s0 * 1.35))
        fit, rmse = _evaluate(src, m, fine)
        method = "auto+icp" if refine else "auto"

    sim = Similarity.from_matrix(m)
    if fit < min_fitness:
        raise AlignmentError(
            f"alignment did not converge ({method}): fitness {fit:.3f} is below {min_fitness:.2f} "
            f"(share of splat points within {2 * fine.voxel:.3g} of the cloud); the splat and cloud may not "
            "overlap, or give at least 3 anchor pairs",
            detail={"fitness": fit, "rmse": rmse, "method": method})
    return AlignResult(
        scale=float(sim.scale),
        rotation=tuple(tuple(float(v) for v in row) for row in sim.rotation),
        translation=tuple(float(v) for v in sim.translation),
        matrix=tuple(tuple(float(v) for v in row) for row in sim.matrix),
        rmse=float(rmse), fitness=float(fit), method=method)
