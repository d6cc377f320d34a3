"""Camera operations of the active perception loop: build, aim, focus, orbit, pan, project and back-project.

Every pose is an `asbuilt.core.messages.Camera`: pinhole K (pixels) and world_to_camera (4x4, OpenCV axes:
x right, y down, z forward). Pixel (row i, column j) has its centre at u = j + 0.5, v = i + 0.5; depth is the
camera-space z (metres along the optical axis), the same depth the renderer writes."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import InputError
from .messages import Camera

WORLD_UP = (0.0, 0.0, 1.0)
"""Default world up axis (z-up, as laser scans and IFC are)."""


def _vec3(v: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise InputError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise InputError(f"{name} must not be a zero vector")
    return v / n


def _points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (M, 3), got {p.shape}")
    return p


def intrinsics(width: int, height: int, fov_deg: float) -> np.ndarray:
    """K (3, 3) float64 with square pixels, horizontal field of view `fov_deg`, principal point at the centre."""
    if not (0.0 < fov_deg < 180.0):
        raise InputError(f"fov_deg must be in (0, 180), got {fov_deg}")
    if width <= 0 or height <= 0:
        raise InputError(f"image size must be positive, got {width}x{height}")
    f = 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def _camera(K: np.ndarray, world_from_camera_rot: np.ndarray, eye: np.ndarray, width: int, height: int,
            background: Sequence[float] = (0.0, 0.0, 0.0)) -> Camera:
    R = world_from_camera_rot.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return Camera(width=width, height=height, K=K, world_to_camera=T, background=tuple(background))


def _aim(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """world_from_camera rotation (columns x right, y down, z forward) looking from eye at target."""
    forward = _unit(target - eye, "target - eye")
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:
        # Looking along the up axis: any perpendicular right vector will do.
        alt = np.array([1.0, 0.0, 0.0]) if abs(forward[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        right = np.cross(forward, alt)
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def look_at(
    eye: Sequence[float],
    target: Sequence[float],
    up: Sequence[float] = WORLD_UP,
    width: int = 640,
    height: int = 480,
    fov_deg: float = 60.0,
    background: Sequence[float] = (0.0, 0.0, 0.0),
) -> Camera:
    """A camera at `eye` whose optical axis passes through `target`, image y pointing against `up`."""
    e, t, u = _vec3(eye, "eye"), _vec3(target, "target"), _unit(_vec3(up, "up"), "up")
    return _camera(intrinsics(width, height, fov_deg), _aim(e, t, u), e, width, height, background)


def initial_looks(
    box_min: Sequence[float],
    box_max: Sequence[float],
    width: int = 640,
    height: int = 480,
    fov_deg: float = 70.0,
    n: int = 5,
    up: Sequence[float] = WORLD_UP,
    mode: str = "interior",
) -> list[Camera]:
    """Initial views covering the target box.

    mode "interior" (a room seen from inside): one overview from just inside an upper corner looking at the box
    centre, then n - 1 looks at mid height toward evenly spaced horizontal azimuths (the walls), each taken from
    80 % of the way back toward the opposite wall so that one look spans most of its wall.
    mode "exterior" (an object): n looks from outside, evenly spaced azimuths 30 degrees above the horizon, at the
    distance where the box's bounding sphere fits the narrower field of view."""
    lo, hi = _vec3(box_min, "box_min"), _vec3(box_max, "box_max")
    if not (hi > lo).all():
        raise InputError(f"box_max must exceed box_min on every axis, got {lo.tolist()} .. {hi.tolist()}")
    if n < 1:
        raise InputError(f"n must be at least 1, got {n}")
    u = _unit(_vec3(up, "up"), "up")
    centre = 0.5 * (lo + hi)
    a = np.cross(u, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 1e-6:
        a = np.cross(u, [0.0, 1.0, 0.0])
    a = a / np.linalg.norm(a)
    b = np.cross(u, a)
    K = intrinsics(width, height, fov_deg)
    cams: list[Camera] = []
    if mode == "interior":
        # An upper corner inset by 10 % of the box on each axis (up, -a, -b signs pick which corner).
        corner = np.clip(centre + 0.4 * (hi - lo) * (u - a - b), lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
        cams.append(_camera(K, _aim(corner, centre, u), corner, width, height))
        half = 0.5 * (hi - lo)
        for k in range(n - 1):
            phi = 2.0 * math.pi * k / max(n - 1, 1)
            d = math.cos(phi) * a + math.sin(phi) * b
            # Step back from the centre toward the opposite wall (to 80 % of the way) to see more of this one.
            with np.errstate(divide="ignore"):
                back = float(np.min(np.where(np.abs(d) > 1e-9, half / np.abs(d), np.inf)))
            eye = centre - 0.8 * back * d
            cams.append(_camera(K, _aim(eye, eye + d, u), eye, width, height))
    elif mode == "exterior":
        radius = 0.5 * float(np.linalg.norm(hi - lo))
        half_fov = min(math.atan(0.5 * width / K[0, 0]), math.atan(0.5 * height / K[1, 1]))
        dist = radius / math.sin(half_fov)
        for k in range(n):
            phi = 2.0 * math.pi * k / n
            d = math.cos(math.radians(30)) * (math.cos(phi) * a + math.sin(phi) * b) + math.sin(math.radians(30)) * u
            eye = centre + dist * d
            cams.append(_camera(K, _aim(eye, centre, u), eye, width, height))
    else:
        raise InputError(f"mode must be 'interior' or 'exterior', got {mode!r}")
    return cams[:n]


def _up_of(camera: Camera) -> np.ndarray:
    return -camera.world_from_camera[:3, 1]


def focus(camera: Camera, target_xyz: Sequence[float], target_radius_m: float, pixels: float = 200.0,
          min_distance_m: float = 0.05) -> Camera:
    """Move toward the target along the line from the camera to it, optical axis through the target, until a
    sphere of `target_radius_m` spans about `pixels` pixels across (distance 2 r f / pixels, at least
    `min_distance_m` + r). Intrinsics, image size and background are kept; roll follows the old camera's up."""
    t = _vec3(target_xyz, "target_xyz")
    if not (target_radius_m > 0 and math.isfinite(target_radius_m)):
        raise InputError(f"target_radius_m must be a positive number, got {target_radius_m}")
    if not (pixels > 0 and math.isfinite(pixels)):
        raise InputError(f"pixels must be positive, got {pixels}")
    K = camera.K_array
    f = min(K[0, 0], K[1, 1])
    dist = max(2.0 * target_radius_m * f / pixels, min_distance_m + target_radius_m)
    eye = camera.position
    direction = _unit(t - eye, "target - camera position")
    new_eye = t - direction * dist
    return _camera(K, _aim(new_eye, t, _up_of(camera)), new_eye, camera.width, camera.height, camera.background)


def _axis_rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * Kx + (1 - math.cos(angle_rad)) * (Kx @ Kx)


def orbit(camera: Camera, centroid: Sequence[float], angle_deg: float, axis: Sequence[float] = WORLD_UP) -> Camera:
    """De-occlusion: rotate the camera position by `angle_deg` (right-handed) about the line through `centroid`
    along `axis`, then aim at the centroid; the distance to the centroid is kept."""
    c = _vec3(centroid, "centroid")
    ax = _unit(_vec3(axis, "axis"), "axis")
    if not math.isfinite(angle_deg):
        raise InputError(f"angle_deg must be finite, got {angle_deg}")
    rot = _axis_rotation(ax, math.radians(angle_deg))
    eye = c + rot @ (camera.position - c)
    return _camera(camera.K_array, _aim(eye, c, rot @ _up_of(camera)), eye, camera.width, camera.height,
                   camera.background)


def pan(camera: Camera, direction: Sequence[float], distance: float) -> Camera:
    """Trajectory extension: translate the camera by `distance` metres along the 3D world `direction`,
    orientation unchanged."""
    d = _unit(_vec3(direction, "direction"), "direction")
    if not math.isfinite(distance):
        raise InputError(f"distance must be finite, got {distance}")
    eye = camera.position + distance * d
    return _camera(camera.K_array, camera.world_from_camera[:3, :3], eye, camera.width, camera.height,
                   camera.background)


def project(camera: Camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) -> (uv (M, 2) continuous pixel coordinates, depth (M,) camera z in metres).
    uv is NaN where depth <= 0."""
    p = _points(points)
    T = camera.world_to_camera_array
    pc = p @ T[:3, :3].T + T[:3, 3]
    z = pc[:, 2]
    K = camera.K_array
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * pc[:, 0] / z + K[0, 1] * pc[:, 1] / z + K[0, 2]
        v = K[1, 1] * pc[:, 1] / z + K[1, 2]
    uv = np.stack([u, v], axis=1)
    uv[z <= 0] = np.nan
    return uv, z


def in_frustum(camera: Camera, points: np.ndarray, near: float = 0.01, far: float = math.inf) -> np.ndarray:
    """(M,) bool: in front of the camera (near < z < far) and inside the image."""
    uv, z = project(camera, points)
    with np.errstate(invalid="ignore"):
        return ((z > near) & (z < far) & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width)
                & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height))


def visible(camera: Camera, points: np.ndarray, depth_map: np.ndarray, tol: float = 0.05) -> np.ndarray:
    """(M,) bool: in the frustum and not occluded, i.e. z <= depth_map[v, u] + tol at the point's pixel
    (depth_map (H, W) metres; pixels with depth <= 0 or NaN hold nothing and occlude nothing)."""
    d = np.asarray(depth_map, dtype=np.float64)
    if d.shape != (camera.height, camera.width):
        raise InputError(f"depth_map must have shape ({camera.height}, {camera.width}), got {d.shape}")
    inside = in_frustum(camera, points)
    uv, z = project(camera, points)
    out = np.zeros(len(z), dtype=bool)
    idx = np.nonzero(inside)[0]
    cols = np.floor(uv[idx, 0]).astype(np.int64)
    rows = np.floor(uv[idx, 1]).astype(np.int64)
    surface = d[rows, cols]
    empty = ~np.isfinite(surface) | (surface <= 0)
    out[idx] = empty | (z[idx] <= surface + tol)
    return out


def backproject(camera: Camera, depth_m: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """World points (M, 3) of the pixels where mask is true and depth is finite and > 0, through their centres,
    in row-major pixel order. depth_m (H, W) camera z in metres; mask (H, W) bool or None for all pixels."""
    d = np.asarray(depth_m, dtype=np.float64)
    if d.shape != (camera.height, camera.width):
        raise InputError(f"depth_m must have shape ({camera.height}, {camera.width}), got {d.shape}")
    m = np.ones_like(d, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != d.shape:
        raise InputError(f"mask must have shape {d.shape}, got {m.shape}")
    with np.errstate(invalid="ignore"):
        m = m & np.isfinite(d) & (d > 0)
    rows, cols = np.nonzero(m)
    z = d[rows, cols]
    K = camera.K_array
    y = (rows + 0.5 - K[1, 2]) / K[1, 1] * z
    x = (cols + 0.5 - K[0, 2] - K[0, 1] * y / np.where(z > 0, z, 1)) / K[0, 0] * z
    pc = np.stack([x, y, z], axis=1)
    Tinv = camera.world_from_camera
    return pc @ Tinv[:3, :3].T + Tinv[:3, 3]
