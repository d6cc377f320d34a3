"""Robust primitive fitting per instance: RANSAC planes, cylinders (PCA + circle fit + robust refinement), boxes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np
from scipy import ndimage
from scipy.optimize import least_squares
from scipy.spatial import ConvexHull, QhullError

from asbuilt.core.errors import InputError


LM_POINTS = 1500
"""Most points one robust cylinder refinement uses (a spread subsample)."""


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def canonical_sign(v: np.ndarray) -> np.ndarray:
    """The same direction with its largest-magnitude component made positive (a stable sign for axes)."""
    return -v if v[int(np.argmax(np.abs(v)))] < 0 else v


def _l(v: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(v).reshape(-1)]


@dataclass(frozen=True)
class Plane:
    """A planar patch: unit `normal` (3,), `offset` with normal·x = offset (m), rectangle `center` (3,),
    in-plane unit `axes` (2, 3) (major first), `half_extents` (2,) m, inlier `rmse` m, `coverage` in 0..1
    (share of the rectangle's grid cells holding points; low means holes, e.g. occlusion)."""

    normal: np.ndarray
    offset: float
    center: np.ndarray
    axes: np.ndarray
    half_extents: np.ndarray
    rmse: float
    inlier_ratio: float
    coverage: float
    n_points: int

    kind = "plane"

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance (m) of points (..., 3) to the infinite plane, positive on the normal's side."""
        return np.asarray(p) @ self.normal - self.offset

    def in_plane(self, p: np.ndarray) -> np.ndarray:
        """Rectangle coordinates (..., 2) m of points (..., 3) projected onto the plane."""
        return (np.asarray(p) - self.center) @ self.axes.T

    def inside(self, p: np.ndarray, margin: float = 0.0) -> bool:
        """Whether point (3,) projects inside the rectangle grown by `margin` m."""
        uv = self.in_plane(p)
        return bool(np.all(np.abs(uv) <= self.half_extents + margin))

    def patch_distance(self, p: np.ndarray) -> float:
        """Distance (m) from point (3,) to the rectangle (not the infinite plane)."""
        uv = self.in_plane(p)
        outside = np.maximum(np.abs(uv) - self.half_extents, 0.0)
        return float(np.hypot(np.linalg.norm(outside), self.signed_distance(p)))

    @property
    def size(self) -> float:
        """Largest side of the rectangle (m)."""
        return float(2 * self.half_extents.max())

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) rectangle corners, counter-clockwise seen from the normal side."""
        u, v = self.axes * self.half_extents[:, None]
        return np.stack([self.center - u - v, self.center + u - v, self.center + u + v, self.center - u + v])

    def to_dict(self) -> dict:
        """JSON-safe description for the scene graph."""
        return {
            "kind": "plane",
            "normal": _l(self.normal),
            "offset": float(self.offset),
            "center": _l(self.center),
            "axes": [_l(a) for a in self.axes],
            "half_extents": _l(self.half_extents),
            "corners": [_l(c) for c in self.corners],
            "rmse": self.rmse,
            "inlier_ratio": self.inlier_ratio,
            "coverage": self.coverage,
            "n_points": self.n_points,
        }


@dataclass(frozen=True)
class Cylinder:
    """A finite cylinder: unit `axis` (3,) from `start` to `end` (3,) m (extreme inlier projections), `radius` m,
    radial `rmse` m, `coverage` in 0..1 (share of axial bins holding points)."""

    axis: np.ndarray
    start: np.ndarray
    end: np.ndarray
    radius: float
    rmse: float
    inlier_ratio: float
    coverage: float
    n_points: int

    kind = "cylinder"

    @property
    def length(self) -> float:
        """Axis length (m)."""
        return float(np.linalg.norm(self.end - self.start))

    @property
    def center(self) -> np.ndarray:
        """Midpoint of the axis (3,)."""
        return (self.start + self.end) / 2

    @property
    def size(self) -> float:
        """Largest dimension (m)."""
        return max(self.length, 2 * self.radius)

    def endpoint(self, end: int) -> np.ndarray:
        """Axis end 0 (start) or 1 (end) (3,)."""
        return self.start if end == 0 else self.end

    def outward(self, end: int) -> np.ndarray:
        """Unit direction leaving the pipe at `end` (3,)."""
        return -self.axis if end == 0 else self.axis

    def closest_on_axis(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        """Closest point (3,) on the axis segment to p and its parameter in 0..1 from start to end."""
        d = self.end - self.start
        L2 = float(d @ d)
        t = 0.0 if L2 == 0 else float(np.clip((np.asarray(p) - self.start) @ d / L2, 0.0, 1.0))
        return self.start + t * d, t

    def to_dict(self) -> dict:
        """JSON-safe description for the scene graph."""
        return {
            "kind": "cylinder",
            "axis": _l(self.axis),
            "start": _l(self.start),
            "end": _l(self.end),
            "radius": self.radius,
            "length": self.length,
            "rmse": self.rmse,
            "inlier_ratio": self.inlier_ratio,
            "coverage": self.coverage,
            "n_points": self.n_points,
        }


@dataclass(frozen=True)
class Box:
    """An oriented box for compact objects: `center` (3,), unit `axes` (3, 3) rows, `half_extents` (3,) m and
    `radius` m (largest distance of a point from the centre)."""

    center: np.ndarray
    axes: np.ndarray
    half_extents: np.ndarray
    radius: float
    n_points: int

    kind = "box"

    @property
    def size(self) -> float:
        """Largest side (m)."""
        return float(2 * self.half_extents.max())

    def distance(self, p: np.ndarray) -> float:
        """Distance (m) from point (3,) to the box (0 inside)."""
        local = (np.asarray(p) - self.center) @ self.axes.T
        return float(np.linalg.norm(np.maximum(np.abs(local) - self.half_extents, 0.0)))

    def to_dict(self) -> dict:
        """JSON-safe description for the scene graph."""
        return {
            "kind": "box",
            "center": _l(self.center),
            "axes": [_l(a) for a in self.axes],
            "half_extents": _l(self.half_extents),
            "radius": self.radius,
            "n_points": self.n_points,
        }


Primitive = Union[Plane, Cylinder, Box]


def _check_points(points: np.ndarray, minimum: int, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{what}: points must be (M, 3), got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise InputError(f"{what}: points must be finite")
    if len(pts) < minimum:
        raise InputError(f"{what}: needs at least {minimum} points, got {len(pts)}")
    return pts


def _subsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return points if len(points) <= n else points[rng.choice(len(points), n, replace=False)]


def _pca(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid (3,), variances (3,) descending and their unit directions (3, 3) rows."""
    c = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - c, full_matrices=False)
    var = np.zeros(3)
    var[: len(s)] = s**2 / max(len(points), 1)
    axes = np.eye(3) if vt.shape[0] < 3 else vt
    return c, var, axes


def _grid_coverage(coords: np.ndarray, lo: np.ndarray, hi: np.ndarray, per_cell: float = 5.0) -> float:
    """Share of occupied cells of a grid over [lo, hi] (k dims) sized for ~`per_cell` points a cell if uniform."""
    span = np.maximum(hi - lo, 1e-9)
    k = coords.shape[1]
    n = len(coords)
    cells_total = max(1.0, n / per_cell)
    cell = (np.prod(span) / cells_total) ** (1.0 / k)
    shape = np.maximum(1, np.floor(span / cell).astype(int))
    idx = np.clip(((coords - lo) / span * shape).astype(int), 0, shape - 1)
    flat = np.ravel_multi_index(tuple(idx.T), tuple(shape))
    return float(len(np.unique(flat)) / np.prod(shape))


def fit_plane(
    points: np.ndarray,
    *,
    inlier_m: float = 0.02,
    iterations: int = 256,
    max_points: int = 4000,
    seed: int = 0,
) -> Plane:
    """RANSAC plane on (M, 3) points (metres), refined by PCA on the inliers twice; rectangle from the inliers.

    Horizontal planes get an upward normal; others a normal with its largest component positive."""
    pts = _check_points(points, 3, "plane fit")
    rng = np.random.default_rng(seed)
    sample = _subsample(pts, max_points, rng)
    tri = sample[rng.integers(0, len(sample), size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    if not ok.any():
        raise InputError("plane fit: points are collinear or coincident")
    normals = normals[ok] / norms[ok, None]
    offsets = np.einsum("kj,kj->k", normals, tri[ok, 0])
    counts = (np.abs(sample @ normals.T - offsets) <= inlier_m).sum(axis=0)
    best = int(np.argmax(counts))
    n, d = normals[best], offsets[best]
    inl = np.abs(pts @ n - d) <= inlier_m
    for _ in range(2):
        if inl.sum() < 3:
            break
        c, _, axes = _pca(pts[inl])
        n = axes[2]
        d = float(n @ c)
        inl = np.abs(pts @ n - d) <= inlier_m
    if inl.sum() < 3:
        raise InputError("plane fit: no plane holds three points within the inlier distance")
    n = _unit(n)
    n = n if abs(n[2]) > 0.9 and n[2] > 0 else (-n if abs(n[2]) > 0.9 else canonical_sign(n))
    c, _, axes = _pca(pts[inl])
    u0 = _unit(axes[0] - (axes[0] @ n) * n)
    v0 = np.cross(n, u0)
    keep = np.flatnonzero(inl)
    main = _main_patches((pts[keep] - c) @ np.stack([u0, v0]).T)
    keep = keep[main] if main.any() else keep
    inl = np.zeros(len(pts), dtype=bool)
    inl[keep] = True
    inliers = pts[inl]
    c = inliers.mean(axis=0)
    d = float(n @ c)
    angle = _min_area_angle((inliers - c) @ np.stack([u0, v0]).T)
    u = canonical_sign(_unit(np.cos(angle) * u0 + np.sin(angle) * v0))
    v = np.cross(n, u)
    uv = (inliers - c) @ np.stack([u, v]).T
    lo, hi = _trimmed_range(uv)
    if hi[1] - lo[1] > hi[0] - lo[0]:
        u = canonical_sign(v)
        v = np.cross(n, u)
        uv = (inliers - c) @ np.stack([u, v]).T
        lo, hi = _trimmed_range(uv)
    center = c + ((lo + hi) / 2) @ np.stack([u, v])
    center = center - (center @ n - d) * n
    residual = inliers @ n - d
    return Plane(
        normal=n,
        offset=d,
        center=center,
        axes=np.stack([u, v]),
        half_extents=(hi - lo) / 2,
        rmse=float(np.sqrt(np.mean(residual**2))),
        inlier_ratio=float(inl.mean()),
        coverage=_grid_coverage(uv, lo, hi),
        n_points=len(pts),
    )


def _trimmed_range(uv: np.ndarray, trim: float = 0.0025) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis range of (N, k) coordinates without the outermost `trim` share on each side (stray points)."""
    if len(uv) < 400:
        return uv.min(axis=0), uv.max(axis=0)
    return np.quantile(uv, trim, axis=0), np.quantile(uv, 1 - trim, axis=0)


def _main_patches(uv: np.ndarray, per_cell: float = 3.0, share: float = 0.02, min_points: int = 5) -> np.ndarray:
    """Boolean (N,) mask of the in-plane points (N, 2) in 8-connected patches of occupied grid cells (grid sized
    for ~`per_cell` points a cell) holding at least `share` of the points: drops stray coplanar points, keeps
    the parts of a surface split by an occluder. All false when every patch is that small (points strewn apart)."""
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    cell = float(np.sqrt(np.prod(span) * per_cell / max(len(uv), 1)))
    cell = max(cell, float(span.max()) / 2000)
    shape = np.maximum(1, np.ceil(span / cell).astype(int))
    idx = np.minimum(((uv - lo) / cell).astype(int), shape - 1)
    grid = np.zeros(tuple(shape), dtype=bool)
    grid[idx[:, 0], idx[:, 1]] = True
    labels, count = ndimage.label(grid, structure=np.ones((3, 3), dtype=int))
    if count <= 1:
        return np.ones(len(uv), dtype=bool)
    point_labels = labels[idx[:, 0], idx[:, 1]]
    sizes = np.bincount(point_labels, minlength=count + 1)
    return sizes[point_labels] >= max(min_points, share * len(uv))


def _min_area_angle(xy: np.ndarray) -> float:
    """Rotation (radians) of the minimum-area rectangle around (N, 2) points, from the convex hull's edges."""
    try:
        hull = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):
        return 0.0
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2)
    best, best_area = 0.0, np.inf
    for a in np.unique(angles):
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        q = hull @ rot
        area = float(np.prod(q.max(axis=0) - q.min(axis=0)))
        if area < best_area:
            best, best_area = float(a), area
    return best


def _near_principal_line(pts: np.ndarray, inlier_m: float, rounds: int = 3) -> np.ndarray:
    """Boolean (N,) mask of points near the principal line, trimming far outliers (distance > 3 x median)."""
    mask = np.ones(len(pts), dtype=bool)
    for _ in range(rounds):
        c, _, axes = _pca(pts[mask])
        q = pts - c
        d = np.linalg.norm(q - np.outer(q @ axes[0], axes[0]), axis=1)
        new = d <= 3 * float(np.median(d[mask])) + inlier_m
        if new.sum() < 6 or (new == mask).all():
            break
        mask = new
    return mask


def _ransac_circle(xy: np.ndarray, inlier_m: float, iterations: int = 128, seed: int = 0,
                   score_points: int = 1000) -> tuple[np.ndarray, float]:
    """Circle (centre (2,), radius) through the most of the (N, 2) points within 2 x inlier_m, refined
    algebraically on them; the plain algebraic fit when no sampled triple does better."""
    rng = np.random.default_rng(seed)
    tri = xy[rng.integers(0, len(xy), size=(iterations, 3))]
    A = np.concatenate([2 * tri, np.ones((iterations, 3, 1))], axis=2)
    b = (tri**2).sum(axis=2)
    ok = np.abs(np.linalg.det(A)) > 1e-12
    best = _circle_fit(xy)
    if not ok.any():
        return best
    sol = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    centres = sol[:, :2]
    radii = np.sqrt(np.maximum(sol[:, 2] + (centres**2).sum(axis=1), 0.0))
    probe = _subsample(xy, score_points, rng)
    dist = np.linalg.norm(probe[None, :, :] - centres[:, None, :], axis=2)
    counts = (np.abs(dist - radii[:, None]) <= 2 * inlier_m).sum(axis=1)
    k = int(np.argmax(counts))
    near = np.abs(np.linalg.norm(xy - centres[k], axis=1) - radii[k]) <= 2 * inlier_m
    if near.sum() >= 3:
        best = _circle_fit(xy[near])
    return best


def _circle_fit(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) circle through (N, 2) points: centre (2,) and radius."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = sol[:2]
    r2 = sol[2] + centre @ centre
    return centre, float(np.sqrt(max(r2, 1e-12)))


def _cylinder_residuals(
    params: np.ndarray, pts: np.ndarray, c: np.ndarray, a0: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> np.ndarray:
    """Radial residuals (N,) m of points to the cylinder (axis tilt alpha, beta; centre x, y; radius r)."""
    alpha, beta, x, y, r = params
    a = _unit(a0 + alpha * e1 + beta * e2)
    p = c + x * e1 + y * e2
    q = pts - p
    radial = q - np.outer(q @ a, a)
    return np.linalg.norm(radial, axis=1) - r


def _fit_cylinder_from(pts: np.ndarray, a0: np.ndarray, inlier_m: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """One robust cylinder fit from an initial axis: (axis, point on axis, radius, robust cost)."""
    c = pts.mean(axis=0)
    helper = np.eye(3)[int(np.argmin(np.abs(a0)))]
    e1 = _unit(np.cross(a0, helper))
    e2 = np.cross(a0, e1)
    xy = (pts - c) @ np.stack([e1, e2]).T
    centre, r0 = _ransac_circle(xy, inlier_m)
    extent = float(np.ptp(pts @ a0)) + 1e-9
    r0 = min(r0, 10 * extent)
    x0 = np.array([0.0, 0.0, centre[0], centre[1], r0])
    lm = pts if len(pts) <= LM_POINTS else pts[np.linspace(0, len(pts) - 1, LM_POINTS).astype(int)]
    sol = least_squares(
        _cylinder_residuals, x0, args=(lm, c, a0, e1, e2), loss="cauchy", f_scale=inlier_m, method="trf", max_nfev=200
    )
    alpha, beta, x, y, r = sol.x
    a = _unit(a0 + alpha * e1 + beta * e2)
    return a, c + x * e1 + y * e2, abs(float(r)), float(sol.cost)


def fit_cylinder(points: np.ndarray, *, inlier_m: float = 0.01, max_points: int = 4000, seed: int = 0) -> Cylinder:
    """Cylinder on (M, 3) points (metres): PCA axis, algebraic circle in the cross-section, robust (soft-L1)
    least-squares refinement of axis, centre and radius, then a refit on the inliers (|residual| within
    max(inlier_m, 3 MAD)). Works on partial arcs (one-sided scans). Endpoints are the extreme inlier
    projections on the axis. Other PCA axes are tried when the first does not fit (short, stubby pieces)."""
    pts = _check_points(points, 6, "cylinder fit")
    rng = np.random.default_rng(seed)
    sample = _subsample(pts, max_points, rng)
    _, var, axes = _pca(sample)
    if var[1] <= 1e-12:
        raise InputError("cylinder fit: points are collinear")
    sample = sample[_near_principal_line(sample, inlier_m)]
    _, _, axes = _pca(sample)
    candidates = []
    for k in range(3):
        a, p, r, cost = _fit_cylinder_from(sample, axes[k], inlier_m)
        res = _cylinder_residuals(np.array([0, 0, 0, 0, r]), sample, p, *_perp(a))
        rmse = float(np.sqrt(np.mean(res**2)))
        length = float(np.ptp(sample @ a))
        candidates.append((rmse, a, p, r, length))
        if k == 0 and rmse <= 2 * inlier_m and length >= 2 * r:
            break
    rmse, a, p, r, _ = min(candidates, key=lambda t: t[0])
    res = _cylinder_residuals(np.array([0, 0, 0, 0, r]), pts, p, *_perp(a))
    mad = float(np.median(np.abs(res - np.median(res)))) * 1.4826
    inl = np.abs(res) <= max(inlier_m, 3 * mad)
    if inl.sum() >= 6 and inl.sum() < len(pts):
        a, p, r, _ = _fit_cylinder_from(_subsample(pts[inl], max_points, rng), a, inlier_m)
        res = _cylinder_residuals(np.array([0, 0, 0, 0, r]), pts, p, *_perp(a))
        inl = np.abs(res) <= max(inlier_m, 3 * mad)
    a = canonical_sign(_unit(a))
    inliers = pts[inl] if inl.sum() >= 2 else pts
    t = (inliers - p) @ a
    t0, t1 = float(t.min()), float(t.max())
    bins = max(1, min(100, int(len(t) / 5)))
    occupied = len(np.unique(np.clip(((t - t0) / max(t1 - t0, 1e-9) * bins).astype(int), 0, bins - 1)))
    return Cylinder(
        axis=a,
        start=p + t0 * a,
        end=p + t1 * a,
        radius=r,
        rmse=float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else float(np.sqrt(np.mean(res**2))),
        inlier_ratio=float(inl.mean()),
        coverage=occupied / bins,
        n_points=len(pts),
    )


def _perp(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = _unit(np.cross(a, helper))
    return a, e1, np.cross(a, e1)


def fit_box(points: np.ndarray) -> Box:
    """PCA-oriented bounding box of (M, 3) points (metres) with the largest point distance as radius."""
    pts = _check_points(points, 1, "box fit")
    c, _, axes = _pca(pts)
    axes = np.stack([canonical_sign(a) for a in axes])
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    local = (pts - c) @ axes.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    center = c + ((lo + hi) / 2) @ axes
    return Box(
        center=center,
        axes=axes,
        half_extents=(hi - lo) / 2,
        radius=float(np.linalg.norm(pts - center, axis=1).max()),
        n_points=len(pts),
    )
