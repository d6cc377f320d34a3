"""Per-mask 3D geometry and appearance descriptors of back-projected scan points (sent in LabelMasksTask.features).

Every value is a plain float / int / bool / str or list of floats, so the dict travels as msgpack and JSON.
World frame: metres, z up. Keys (units in brackets):

- `n_points` [count] number of points used.
- `centroid` [m, (3,)] mean point.
- `extent` [m, (3,)] robust sizes along the principal axes (1st-99th percentile), sorted largest first.
- `aabb_size` [m, (3,)] robust world-axis sizes (dx, dy, dz).
- `z_min`, `z_max` [m] robust lowest / highest point; `vertical_span_m` [m] = z_max - z_min.
- `horizontal_span_m` [m] robust size along the largest horizontal principal direction.
- `height_above_floor_m` [m] z_min - floor_z; `top_above_floor_m` [m] z_max - floor_z.
- `below_ceiling_m` [m] ceiling_z - z_max.
- `eigenvalues` [m², (3,)] covariance eigenvalues, largest first.
- `linearity` [0..1] 1 - sqrt(l2/l1): 1 for a line, 0 when the two largest spreads are equal.
- `planarity` [0..1] 1 - sqrt(l3/l2): 1 for a thin plate, 0 for an isotropic cross-section.
- `scattering` [0..1] sqrt(l3/l1): 1 for a blob.
- `normal` [(3,)] unit normal of the best plane (smallest principal axis), sign with nz >= 0.
- `orientation` 'horizontal' (plane normal within 20° of z), 'vertical' (normal within 20° of the xy plane), or 'oblique'.
- `axis` [(3,)] unit principal direction; `axis_orientation` 'vertical' | 'horizontal' | 'oblique' (same 20° rule).
- `cylinder_radius_m` [m], `cylinder_rmse_m` [m] circle fit of the points projected on the plane across `axis`;
  `cylindricity` [0..1] = linearity x fit quality (1 - rmse / radius) x depth of the cross-section (its thinner
  extent over half the radius, at most 1: a flat strip is no cylinder), 0 when the fit fails.
- `section_radius_m` [m], `section_inlier_fraction` [0..1], `section_arc_deg` [deg]: robust circle fit of the same
  cross-section (best of seeded 3-point samples, inliers within 3-10 mm, 15 % of the radius, refitted on its inliers), the
  share of points on that circle and the angle the inliers cover seen from its centre (a pipe seen from one side
  covers 90-180°; a flat strip or an L-shaped edge fits a wide circle over a small angle). 0 when no circle fits.
- `length_m` [m] extent along `axis`.
- `plane_inlier_fraction` [0..1] share of the points within 15 mm of the segment's best RANSAC plane;
  `inlier_planarity` [0..1] `planarity` of those points alone (a screen masked with a piece of the urinal beside it
  is still mostly one flat plate).
- `touches_floor`, `touches_ceiling` [bool] within `contact_tol_m` of the floor / ceiling height.
- `wall_distance_m` [m] (only with `walls`) smallest distance from the points to any wall plane (5th percentile);
  `touches_wall` [bool] within `contact_tol_m`; `on_wall_plane` [bool] planar, parallel to a wall (normals within 15°)
  and all its points within `contact_tol_m` of that wall; `wall_angle_deg` [deg] angle between the segment's plane
  normal and the normal of the wall its points lie nearest to in the median (0: parallel to it, as glazing; 90:
  standing across it, as a urinal screen); `wall_setback_m` [m] for a plate parallel to a wall (normals within 15°)
  with all its points within 0.25 m of it, their median distance to that wall (a door leaf or a pane set into the
  wall's thickness); absent otherwise.
- `pipe_distance_m` [m] (only with `pipes`) smallest gap from the points to any pipe surface; `touches_pipe` [bool];
  `pipe_end_distance_m` [m] distance from the centroid to the nearest pipe end point (a sprinkler sits at an end);
  `pipe_radius_m` [m] radius of the nearest pipe (a valve body is much thicker than its pipe, a clamp is not).
- `color_rgb` [0..255, (3,)] mean colour; `color_hsv` [(3,)] hue in degrees 0..360, saturation and value 0..1 (of the mean).
- `brightness` [0..1] mean of per-point HSV value.
- `box_dark_share` [0..1] (only with `box_colors`) share of dark points (mean RGB under 0.35 of full scale) among
  every scan point inside the segment's bounding box, whoever holds them: a grille's slots between its bars, which
  a mask over the bars alone leaves to the ceiling behind, show here; a luminaire's diffuser has none.
- `mask_area_px` [px], `mask_bbox` [px, (x0, y0, x1, y1)] when given.
"""

from __future__ import annotations

import colorsys
from typing import Any, Sequence

import numpy as np

from .errors import InputError
from .planes import ransac_plane

_ORIENT_COS = float(np.cos(np.deg2rad(20.0)))
_SIN20 = float(np.sin(np.deg2rad(20.0)))
_PLANE_TOL_M = 0.015
DARK = 0.35
"""Mean RGB (share of full scale) below which a scan point counts as dark in `box_dark_share`."""
"""Points this close to a segment's best RANSAC plane count as lying on it (scan noise plus panel relief)."""


def _orientation_of_normal(n: np.ndarray) -> str:
    nz = abs(float(n[2]))
    if nz >= _ORIENT_COS:
        return "horizontal"
    if nz <= _SIN20:
        return "vertical"
    return "oblique"


def _orientation_of_axis(a: np.ndarray) -> str:
    az = abs(float(a[2]))
    if az >= _ORIENT_COS:
        return "vertical"
    if az <= _SIN20:
        return "horizontal"
    return "oblique"


def _robust_span(v: np.ndarray) -> float:
    if v.size < 2:
        return 0.0
    lo, hi = np.percentile(v, [1.0, 99.0])
    return float(hi - lo)


def _fit_circle(uv: np.ndarray) -> tuple[float, float]:
    """Algebraic (Kasa) circle fit of (N, 2) points; returns (radius, rmse) or (0, inf) when degenerate."""
    if uv.shape[0] < 5:
        return 0.0, float("inf")
    a = np.column_stack([2.0 * uv, np.ones(len(uv))])
    b = (uv**2).sum(axis=1)
    try:
        sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    except np.linalg.LinAlgError:
        return 0.0, float("inf")
    cx, cy, c = sol
    r2 = c + cx * cx + cy * cy
    if not np.isfinite(r2) or r2 <= 0:
        return 0.0, float("inf")
    r = float(np.sqrt(r2))
    resid = np.hypot(uv[:, 0] - cx, uv[:, 1] - cy) - r
    return r, float(np.sqrt(np.mean(resid**2)))


def _section_tol(r: np.ndarray | float) -> np.ndarray | float:
    """Inlier band [m] of a cross-section circle of radius r: 3 mm, growing to 15 % of r, at most 10 mm."""
    return np.clip(0.15 * np.asarray(r), 0.003, 0.01)


def robust_circle(uv: np.ndarray, max_radius: float, samples: int = 64, max_points: int = 1500,
                  seed: int = 0) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Robust circle of (N, 2) cross-section points [m]: (centre (2,), radius, (N,) inlier mask within
    `_section_tol`), by 3-point RANSAC refined with a least-squares fit on the inliers; None when no circle
    of radius 3 mm..max_radius holds 3 points."""
    rng = np.random.default_rng(seed)
    sub = uv[rng.choice(len(uv), max_points, replace=False)] if len(uv) > max_points else uv
    n = len(sub)
    if n < 8:
        return None
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(samples)])
    a, b, c = sub[idx[:, 0]], sub[idx[:, 1]], sub[idx[:, 2]]
    d = 2.0 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    ok = np.abs(d) > 1e-12
    d = np.where(ok, d, 1.0)
    a2, b2, c2 = (a**2).sum(1), (b**2).sum(1), (c**2).sum(1)
    ux = (a2 * (b[:, 1] - c[:, 1]) + b2 * (c[:, 1] - a[:, 1]) + c2 * (a[:, 1] - b[:, 1])) / d
    uy = (a2 * (c[:, 0] - b[:, 0]) + b2 * (a[:, 0] - c[:, 0]) + c2 * (b[:, 0] - a[:, 0])) / d
    r = np.hypot(a[:, 0] - ux, a[:, 1] - uy)
    ok &= (r >= 0.003) & (r <= max_radius)
    if not ok.any():
        return None
    ux, uy, r = ux[ok], uy[ok], r[ok]
    resid = np.abs(np.hypot(sub[None, :, 0] - ux[:, None], sub[None, :, 1] - uy[:, None]) - r[:, None])
    k = int((resid <= _section_tol(r)[:, None]).sum(axis=1).argmax())
    centre, rad = np.array([ux[k], uy[k]]), float(r[k])
    inl = np.abs(np.hypot(uv[:, 0] - centre[0], uv[:, 1] - centre[1]) - rad) <= _section_tol(rad)
    if inl.sum() >= 5:
        q = uv[inl]
        sol, *_ = np.linalg.lstsq(np.column_stack([2.0 * q, np.ones(len(q))]), (q**2).sum(axis=1), rcond=None)
        r2 = float(sol[2] + sol[0] ** 2 + sol[1] ** 2)
        if np.isfinite(r2) and 0.003**2 <= r2 <= max_radius**2:
            centre, rad = np.array([sol[0], sol[1]]), float(np.sqrt(r2))
            inl = np.abs(np.hypot(uv[:, 0] - centre[0], uv[:, 1] - centre[1]) - rad) <= _section_tol(rad)
    if inl.sum() < 3:
        return None
    return centre, rad, inl


def _robust_section(uv: np.ndarray, max_radius: float, samples: int = 64, max_points: int = 1500) -> tuple[float, float, float]:
    """Robust circle of (N, 2) cross-section points [m]: (radius, inlier fraction, arc covered [deg]).

    Hangers, brackets or a wall behind a pipe are outliers; (0, 0, 0) when no circle under max_radius fits."""
    fit = robust_circle(uv, max_radius, samples, max_points)
    if fit is None:
        return 0.0, 0.0, 0.0
    (cx, cy), rad, inl = fit
    ang = np.sort(np.arctan2(uv[inl, 1] - cy, uv[inl, 0] - cx))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    return rad, float(inl.mean()), float(np.degrees(2 * np.pi - gaps.max()))


def _planarity(pts: np.ndarray) -> float:
    """1 - sqrt(l3 / l2) of the (M, 3) points' covariance eigenvalues (1 for a thin plate)."""
    q = pts - pts.mean(axis=0)
    ev = np.sort(np.clip(np.linalg.eigvalsh(q.T @ q / max(len(q) - 1, 1)), 1e-18, None))[::-1]
    return float(1.0 - np.sqrt(ev[2] / ev[1]))


def _walls_array(walls: Any) -> np.ndarray:
    w = np.asarray(walls, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 4:
        raise InputError(f"walls must be (W, 4) planes (nx, ny, nz, d) with n·x + d = 0, got shape {w.shape}")
    norms = np.linalg.norm(w[:, :3], axis=1)
    if np.any(norms < 1e-9) or not np.isfinite(w).all():
        raise InputError("walls: every plane needs a finite non-zero normal")
    return w / norms[:, None]


def _pipe_gap(points: np.ndarray, pipes: Sequence[dict[str, Any]]) -> tuple[float, float, float]:
    """(gap to the nearest pipe surface, centroid distance to the nearest pipe end, that nearest pipe's radius) [m]."""
    best = float("inf")
    end = float("inf")
    radius = 0.0
    c = points.mean(axis=0)
    for p in pipes:
        try:
            a = np.asarray(p["start"], dtype=np.float64)
            b = np.asarray(p["end"], dtype=np.float64)
            r = float(p.get("radius", 0.0))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"pipes: each pipe needs 'start', 'end' [m] and optional 'radius' [m] ({exc})") from exc
        ab = b - a
        L2 = float(ab @ ab)
        t = np.zeros(len(points)) if L2 < 1e-12 else np.clip((points - a) @ ab / L2, 0.0, 1.0)
        d = np.linalg.norm(points - (a + t[:, None] * ab), axis=1) - r
        gap = float(np.percentile(d, 5.0))
        if gap < best:
            best, radius = gap, r
        end = min(end, float(np.linalg.norm(c - a)), float(np.linalg.norm(c - b)))
    return max(best, 0.0), end, radius


def segment_features(
    points: np.ndarray,
    colors: np.ndarray | None,
    *,
    floor_z: float,
    ceiling_z: float,
    walls: Any = None,
    pipes: Sequence[dict[str, Any]] | None = None,
    mask_area_px: int | None = None,
    mask_bbox: Sequence[int] | None = None,
    box_colors: np.ndarray | None = None,
    contact_tol_m: float = 0.05,
) -> dict[str, Any]:
    """Descriptors of one segment: points (M, 3) metres, colors (M, 3) uint8 RGB or None; box_colors (K, 3) the
    colours (same scale as colors) of all scan points inside the segment's bounding box.

    `floor_z` / `ceiling_z` heights [m]; `walls` (W, 4) planes n·x + d = 0 [m]; `pipes` a list of
    {'start': [x,y,z], 'end': [x,y,z], 'radius': r} [m] of already known pipes. Keys: see the module doc."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points must be (M, 3), got shape {pts.shape}")
    finite = np.isfinite(pts).all(axis=1)
    pts = pts[finite]
    if pts.shape[0] < 3:
        raise InputError(f"a segment needs at least 3 finite points, got {pts.shape[0]}")
    if not (np.isfinite(floor_z) and np.isfinite(ceiling_z) and ceiling_z > floor_z):
        raise InputError(f"need finite floor_z < ceiling_z, got {floor_z}, {ceiling_z}")
    out: dict[str, Any] = {"n_points": int(pts.shape[0])}
    centroid = pts.mean(axis=0)
    out["centroid"] = centroid.tolist()
    q = pts - centroid
    cov = q.T @ q / max(len(q) - 1, 1)
    evals, evecs = np.linalg.eigh(cov)
    order = np.argsort(evals)[::-1]
    evals = np.clip(evals[order], 0.0, None)
    evecs = evecs[:, order]
    proj = q @ evecs
    out["extent"] = sorted((_robust_span(proj[:, i]) for i in range(3)), reverse=True)
    out["aabb_size"] = [_robust_span(pts[:, i]) for i in range(3)]
    z_lo, z_hi = (np.percentile(pts[:, 2], [1.0, 99.0]) if len(pts) > 1 else (pts[0, 2], pts[0, 2]))
    out["z_min"], out["z_max"] = float(z_lo), float(z_hi)
    out["vertical_span_m"] = float(z_hi - z_lo)
    out["height_above_floor_m"] = float(z_lo - floor_z)
    out["top_above_floor_m"] = float(z_hi - floor_z)
    out["below_ceiling_m"] = float(ceiling_z - z_hi)
    l1, l2, l3 = (max(float(e), 1e-18) for e in evals)
    out["eigenvalues"] = [float(e) for e in evals]
    out["linearity"] = float(1.0 - np.sqrt(l2 / l1))
    out["planarity"] = float(1.0 - np.sqrt(l3 / l2))
    out["scattering"] = float(np.sqrt(l3 / l1))
    normal = evecs[:, 2] * (1.0 if evecs[2, 2] >= 0 else -1.0)
    out["normal"] = normal.tolist()
    out["orientation"] = _orientation_of_normal(normal)
    axis = evecs[:, 0] * (1.0 if evecs[2, 0] >= 0 else -1.0)
    out["axis"] = axis.tolist()
    out["axis_orientation"] = _orientation_of_axis(axis)
    horiz = np.array([axis[0], axis[1], 0.0]) if out["axis_orientation"] != "vertical" else np.array([evecs[0, 1], evecs[1, 1], 0.0])
    hn = np.linalg.norm(horiz)
    out["horizontal_span_m"] = _robust_span(pts[:, :2] @ (horiz[:2] / hn)) if hn > 1e-9 else 0.0
    out["length_m"] = _robust_span(proj[:, 0])
    radius, rmse = _fit_circle(proj[:, 1:3])
    quality = max(0.0, 1.0 - rmse / radius) if radius > 0 and np.isfinite(rmse) else 0.0
    depth = min(1.0, _robust_span(proj[:, 2]) / (0.5 * radius)) if radius > 0 else 0.0
    out["cylinder_radius_m"] = radius if np.isfinite(rmse) else 0.0
    out["cylinder_rmse_m"] = rmse if np.isfinite(rmse) else -1.0
    out["cylindricity"] = float(out["linearity"] * quality * depth) if 0 < radius < out["length_m"] else 0.0
    sr, sf, sa = _robust_section(proj[:, 1:3], max_radius=max(0.003, 0.5 * out["length_m"]))
    out["section_radius_m"], out["section_inlier_fraction"], out["section_arc_deg"] = sr, sf, sa
    _, inl = ransac_plane(pts, _PLANE_TOL_M, iterations=100, seed=0)
    out["plane_inlier_fraction"] = float(len(inl) / len(pts))
    out["inlier_planarity"] = _planarity(pts[inl]) if len(inl) >= 4 else 0.0
    out["touches_floor"] = bool(out["height_above_floor_m"] <= contact_tol_m)
    out["touches_ceiling"] = bool(out["below_ceiling_m"] <= contact_tol_m)
    if walls is not None:
        w = _walls_array(walls)
        if len(w):
            dist = np.abs(pts @ w[:, :3].T + w[:, 3])
            near = np.percentile(dist, 5.0, axis=0)
            far = np.percentile(dist, 95.0, axis=0)
            k = int(np.argmin(near))
            out["wall_distance_m"] = float(near[k])
            out["touches_wall"] = bool(near[k] <= contact_tol_m)
            k_mid = int(np.argmin(np.median(dist, axis=0)))
            cos_k = min(1.0, abs(float(w[k_mid, :3] @ normal)))
            out["wall_angle_deg"] = float(np.rad2deg(np.arccos(cos_k)))
            parallel = np.abs(w[:, :3] @ normal) >= np.cos(np.deg2rad(15.0))
            out["on_wall_plane"] = bool(out["planarity"] > 0.3 and np.any(parallel & (far <= contact_tol_m)))
            inside = parallel & (far <= 0.25)
            if out["planarity"] > 0.3 and inside.any():
                out["wall_setback_m"] = float(np.median(dist, axis=0)[inside].min())
    if pipes:
        gap, end, radius = _pipe_gap(pts, pipes)
        out["pipe_distance_m"] = gap
        out["pipe_radius_m"] = radius
        out["pipe_end_distance_m"] = end
        out["touches_pipe"] = bool(gap <= contact_tol_m)
    if colors is not None:
        col = np.asarray(colors)
        if col.shape != (finite.shape[0], 3):
            raise InputError(f"colors must be (M, 3) like points, got shape {col.shape}")
        col = col[finite].astype(np.float64)
        if col.max(initial=0.0) <= 1.0 and np.asarray(colors).dtype.kind == "f":
            col = col * 255.0
        mean = col.mean(axis=0)
        out["color_rgb"] = mean.tolist()
        h, s, v = colorsys.rgb_to_hsv(*(np.clip(mean, 0, 255) / 255.0))
        out["color_hsv"] = [float(h * 360.0), float(s), float(v)]
        out["brightness"] = float((col.max(axis=1) / 255.0).mean())
    if box_colors is not None and len(box_colors):
        box = np.asarray(box_colors, np.float64).reshape(-1, 3)
        scale = 1.0 if np.asarray(box_colors).dtype.kind == "f" and box.max(initial=0.0) <= 1.0 else 255.0
        out["box_dark_share"] = float((box.mean(axis=1) / scale < DARK).mean())
    if mask_area_px is not None:
        out["mask_area_px"] = int(mask_area_px)
    if mask_bbox is not None:
        bb = [int(x) for x in mask_bbox]
        if len(bb) != 4:
            raise InputError("mask_bbox must be (x0, y0, x1, y1) pixels")
        out["mask_bbox"] = bb
    return out
