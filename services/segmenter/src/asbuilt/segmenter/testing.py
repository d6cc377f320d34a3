"""Analytic test views: ray-cast rectangles, boxes and cylinders in the camera frame to exact rgb, depth, normals and ids."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Rect:
    """A planar rectangle: centre (3,) m, two in-plane unit axes (3,), half extents (2,) m; inf extents for a plane."""

    centre: tuple[float, float, float]
    axis_u: tuple[float, float, float]
    axis_v: tuple[float, float, float]
    half: tuple[float, float] = (np.inf, np.inf)
    colour: tuple[int, int, int] = (180, 180, 180)


@dataclass(frozen=True)
class Box:
    """An oriented box: centre (3,) m, half sizes (3,) m, rotation (3, 3) box-to-camera."""

    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    rotation: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    colour: tuple[int, int, int] = (200, 80, 60)


@dataclass(frozen=True)
class Cylinder:
    """A closed cylinder: centre (3,) m, unit axis (3,), radius m, half length m."""

    centre: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float
    half_length: float
    colour: tuple[int, int, int] = (60, 90, 200)


@dataclass
class AnalyticView:
    """A ray-cast view: rgb (H, W, 3) uint8, depth_m (H, W) float32 (0 = no hit), normals (H, W, 3) float32,
    instance (H, W) int32 (index into the shape list, -1 = no hit), faces (H, W) int32 (like instance, but each
    face of a box on its own: 6 * instance + face), K (3, 3) float64."""

    rgb: np.ndarray
    depth_m: np.ndarray
    normals: np.ndarray
    instance: np.ndarray
    K: np.ndarray
    shapes: list = field(default_factory=list)
    faces: np.ndarray | None = None


def intrinsics(width: int, height: int, hfov_deg: float = 70.0) -> np.ndarray:
    """Pinhole K (3, 3) with square pixels and the principal point at the image centre."""
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    return np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], dtype=np.float64)


def _rays(width: int, height: int, K: np.ndarray) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    return d  # z component 1: ray parameter t equals depth


def _hit_rect(d: np.ndarray, s: Rect) -> tuple[np.ndarray, np.ndarray]:
    c, a, b = (np.asarray(x, float) for x in (s.centre, s.axis_u, s.axis_v))
    n = np.cross(a, b)
    n /= np.linalg.norm(n)
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (c @ n) / denom
    p = d * t[..., None] - c
    inside = (np.abs(p @ a) <= s.half[0]) & (np.abs(p @ b) <= s.half[1]) & (t > 0) & np.isfinite(t)
    normal = np.broadcast_to(n, d.shape).copy()
    return np.where(inside, t, np.inf), normal


def _hit_box(d: np.ndarray, s: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    R = np.asarray(s.rotation, float)
    c = np.asarray(s.centre, float)
    half = np.asarray(s.half, float)
    o = R.T @ (-c)
    dl = d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / dl
        t2 = (half - o) / dl
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    tmin = np.where(np.isnan(tmin), -np.inf, tmin)
    tmax = np.where(np.isnan(tmax), np.inf, tmax)
    t_near = tmin.max(-1)
    t_far = tmax.min(-1)
    axis = tmin.argmax(-1)
    hit = (t_near <= t_far) & (t_near > 0)
    local = np.zeros(d.shape)
    sign = -np.sign(np.take_along_axis(dl, axis[..., None], -1)[..., 0])
    np.put_along_axis(local, axis[..., None], sign[..., None], -1)
    face = 2 * axis + (sign > 0)
    return np.where(hit, t_near, np.inf), local @ R.T, face


def _hit_cylinder(d: np.ndarray, s: Cylinder) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(s.centre, float)
    a = np.asarray(s.axis, float)
    a /= np.linalg.norm(a)
    oc = -c
    dp = d - (d @ a)[..., None] * a
    op = oc - (oc @ a) * a
    A = (dp * dp).sum(-1)
    B = 2 * (dp @ op)
    C = op @ op - s.radius**2
    disc = B * B - 4 * A * C
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-B - np.sqrt(disc)) / (2 * A)
    h_side = (oc + d * t_side[..., None]) @ a
    side_ok = (disc >= 0) & (t_side > 0) & (np.abs(h_side) <= s.half_length)
    t_best = np.where(side_ok, t_side, np.inf)
    p = d * t_side[..., None] - c
    n_side = p - (p @ a)[..., None] * a
    n_side /= np.maximum(np.linalg.norm(n_side, axis=-1, keepdims=True), 1e-12)
    normal = n_side
    for sgn in (-1.0, 1.0):
        cap = c + sgn * s.half_length * a
        with np.errstate(divide="ignore", invalid="ignore"):
            t_cap = (cap @ a) / (d @ a)
        q = d * t_cap[..., None] - cap
        cap_ok = (t_cap > 0) & ((q * q).sum(-1) <= s.radius**2) & (t_cap < t_best)
        t_best = np.where(cap_ok, t_cap, t_best)
        normal = np.where(cap_ok[..., None], sgn * a, normal)
    return t_best, normal


def render(
    shapes: list,
    width: int = 320,
    height: int = 240,
    *,
    K: np.ndarray | None = None,
    colour_noise: float = 3.0,
    seed: int = 0,
    light: tuple[float, float, float] = (0.3, -0.8, -0.5),
) -> AnalyticView:
    """Ray-cast `shapes` (camera frame, metres) with Lambert shading plus Gaussian colour noise (8-bit units)."""
    K = intrinsics(width, height) if K is None else np.asarray(K, float)
    d = _rays(width, height, K)
    depth = np.full((height, width), np.inf)
    normals = np.zeros((height, width, 3))
    inst = np.full((height, width), -1, np.int32)
    part = np.zeros((height, width), np.int32)
    colour = np.zeros((height, width, 3))
    hitters = {Rect: _hit_rect, Box: _hit_box, Cylinder: _hit_cylinder}
    for i, s in enumerate(shapes):
        t, n, *face = hitters[type(s)](d, s)
        closer = t < depth
        depth = np.where(closer, t, depth)
        normals[closer] = n[closer]
        inst[closer] = i
        part[closer] = face[0][closer] if face else 0
        colour[closer] = s.colour
    facing = (normals * d).sum(-1) > 0
    normals[facing] *= -1
    l_dir = np.asarray(light, float)
    l_dir /= np.linalg.norm(l_dir)
    shade = 0.7 + 0.3 * (normals @ l_dir)
    rng = np.random.default_rng(seed)
    rgb = colour * shade[..., None] + rng.normal(0.0, colour_noise, colour.shape)
    hit = inst >= 0
    rgb = np.where(hit[..., None], np.clip(rgb, 0, 255), 0).astype(np.uint8)
    depth = np.where(hit, depth, 0.0).astype(np.float32)
    faces = np.where(hit, 6 * inst + part, -1).astype(np.int32)
    return AnalyticView(rgb, depth, normals.astype(np.float32), inst, K, list(shapes), faces)


def room(
    *,
    wall: tuple[int, int, int] = (190, 185, 175),
    ceiling: tuple[int, int, int] | None = None,
    floor: tuple[int, int, int] = (120, 110, 100),
    width_m: float = 5.0,
    depth_m: float = 5.0,
    below_m: float = 1.4,
    above_m: float = 1.3,
) -> list:
    """Floor, ceiling, back, left and right walls of a room around a camera looking along +z (y is down)."""
    ceiling = wall if ceiling is None else ceiling
    hw = width_m / 2
    inf = (np.inf, np.inf)
    return [
        Rect((0, below_m, 0), (1, 0, 0), (0, 0, 1), inf, floor),
        Rect((0, -above_m, 0), (1, 0, 0), (0, 0, 1), inf, ceiling),
        Rect((0, 0, depth_m), (1, 0, 0), (0, 1, 0), (hw, np.inf), wall),
        Rect((-hw, 0, 0), (0, 0, 1), (0, 1, 0), (np.inf, np.inf), wall),
        Rect((hw, 0, 0), (0, 0, 1), (0, 1, 0), (np.inf, np.inf), wall),
    ]
