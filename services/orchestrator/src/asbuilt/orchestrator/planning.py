"""Initial looks: camera stations in the free space of the target block (one per room-sized open area), each
looking around and up, so the first pass covers walls, fixtures and ceiling items of every room."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from asbuilt.core import cameras
from asbuilt.core.messages import Camera

from .lifting import Similarity


def visible_cells(occ: np.ndarray, ij: tuple[int, int], reach_cells: float, rays: int = 360) -> np.ndarray:
    """Cells of a 2D occupancy grid (True = occupied) in line of sight of cell `ij` within `reach_cells`: rays
    cast every 360/`rays` degrees stop at the first occupied cell (which is marked seen) or at the border."""
    a = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)[:, None]
    s = np.arange(0.0, reach_cells, 0.5)[None, :]
    ci = np.floor(ij[0] + 0.5 + np.cos(a) * s).astype(int)
    cj = np.floor(ij[1] + 0.5 + np.sin(a) * s).astype(int)
    inside = (ci >= 0) & (ci < occ.shape[0]) & (cj >= 0) & (cj < occ.shape[1])
    hit = np.where(inside, occ[np.clip(ci, 0, occ.shape[0] - 1), np.clip(cj, 0, occ.shape[1] - 1)], True)
    before = np.cumsum(hit, axis=1) - hit == 0
    seen = np.zeros(occ.shape, bool)
    keep = before & inside
    seen[ci[keep], cj[keep]] = True
    return seen


def _open_areas(cells: np.ndarray, min_cells: float) -> np.ndarray:
    """The 4-connected components of `cells` (2D bool) with at least `min_cells` cells."""
    lab, n = ndimage.label(cells)
    if n == 0:
        return np.zeros(cells.shape, bool)
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    big = sizes >= min_cells
    big[0] = False
    return big[lab]


def free_stations(xyz: np.ndarray, lo: np.ndarray, hi: np.ndarray, eye_z: float, *, cell_m: float = 0.1,
                  slab_m: float = 0.6, min_clearance_m: float = 0.6, relative_clearance: float = 0.5,
                  min_points_per_cell: int = 3, max_stations: int = 6, reach_m: float = 6.0,
                  min_area_m2: float = 2.0, max_rooms: int = 16,
                  room_clearance_m: float = 1.0) -> list[tuple[np.ndarray, float]]:
    """Camera stations (x, y, eye_z) with their clearance (m): greedy maxima of the 2D distance to the nearest
    scan point in the horizontal slab eye_z ± slab_m (cells with fewer than `min_points_per_cell` points are
    stray returns, not obstacles; the block border counts as occupied). A station needs min_clearance_m and
    at least `relative_clearance` of the best station's clearance. Open areas of at least `min_area_m2` that no
    earlier station sees (line of sight within `reach_m`: a room behind a wall, not the shadow of a column)
    are served first, so each room gets a station before any room gets a second one; past max_stations, only
    such unseen rooms with room_clearance_m get one (up to max_rooms stations in all), so no room of a large
    block goes unvisited while a gap behind a row of cubicles does not count as a room.

    xyz (N, 3) cloud-frame metres; lo, hi (3,) block corners. Returns them in the order chosen."""
    shape = np.maximum(1, np.ceil((hi[:2] - lo[:2]) / cell_m).astype(int))
    counts = np.zeros(shape, np.int64)
    sl = xyz[np.abs(xyz[:, 2] - eye_z) <= slab_m]
    if len(sl):
        ij = np.clip(((sl[:, :2] - lo[:2]) / cell_m).astype(int), 0, shape - 1)
        np.add.at(counts, (ij[:, 0], ij[:, 1]), 1)
    occ = counts >= min_points_per_cell
    padded = np.pad(~occ, 1, constant_values=False)
    dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * cell_m
    stations: list[tuple[np.ndarray, float]] = []
    taken = np.zeros(shape, bool)
    seen = np.zeros(shape, bool)
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")

    def floor_ok(c: float) -> bool:
        need = min_clearance_m if len(stations) < max_stations else max(min_clearance_m, room_clearance_m)
        return c >= need and not (stations and c < relative_clearance * stations[0][1])

    while len(stations) < max(max_stations, max_rooms):
        d = np.where(taken | seen | ~_open_areas(~seen & (dist >= min_clearance_m), min_area_m2 / cell_m**2), 0.0, dist)
        if not floor_ok(float(d.max())):
            if len(stations) >= max_stations:
                break
            d = np.where(taken, 0.0, dist)
        k = int(np.argmax(d))
        i, j = np.unravel_index(k, shape)
        clearance = float(d[i, j])
        if not floor_ok(clearance):
            break
        xy = lo[:2] + (np.array([i, j]) + 0.5) * cell_m
        stations.append((np.array([xy[0], xy[1], eye_z]), clearance))
        r = max(1.0, 1.8 * clearance) / cell_m
        taken |= (ii - i) ** 2 + (jj - j) ** 2 <= r * r
        seen |= visible_cells(occ, (int(i), int(j)), reach_m / cell_m)
    return stations


def station_looks(eye_cloud: np.ndarray, sim: Similarity, width: int, height: int, fov_deg: float,
                  around: int, up_looks: int, *, pitch_deg: float = -8.0, up_pitch_deg: float = 55.0,
                  phase_deg: float = 0.0) -> list[Camera]:
    """Splat-frame cameras at one station: `around` looks at evenly spaced azimuths (slightly down) and
    `up_looks` tilted toward the ceiling, all from `eye_cloud` (cloud frame)."""
    up_s = sim.rotation.T @ np.array([0.0, 0.0, 1.0])
    eye_s = sim.to_splat(eye_cloud[None])[0]
    out = []

    def _dir(az: float, pitch: float) -> np.ndarray:
        a, p = math.radians(az), math.radians(pitch)
        return np.array([math.cos(a) * math.cos(p), math.sin(a) * math.cos(p), math.sin(p)])

    for k in range(around):
        d = sim.rotation.T @ _dir(phase_deg + 360.0 * k / around, pitch_deg)
        out.append(cameras.look_at(eye_s, eye_s + d, up=up_s, width=width, height=height, fov_deg=fov_deg))
    for k in range(up_looks):
        d = sim.rotation.T @ _dir(phase_deg + 45.0 + 360.0 * k / max(1, up_looks), up_pitch_deg)
        out.append(cameras.look_at(eye_s, eye_s + d, up=up_s, width=width, height=height, fov_deg=fov_deg))
    return out


def ceiling_looks(xyz: np.ndarray, lo: np.ndarray, hi: np.ndarray, floor_z: float, ceiling_z: float,
                  sim: Similarity, width: int, height: int, fov_deg: float, *, eye_share: float = 0.4,
                  overlap: float = 0.85, cell_m: float = 0.1, min_clearance_m: float = 0.3,
                  min_ceiling_points: int = 50, max_looks: int = 12) -> tuple[list[Camera], list[dict]]:
    """Splat-frame cameras looking straight up at the ceiling from a grid of free points at
    floor + eye_share · room height, spaced so neighbouring footprints overlap (`overlap` of a footprint's
    side, spread further when that grid would need more than `max_looks`, so the cap thins the grid instead of
cutting off its far end): ceiling fixtures (lights, vents, sprinkler heads) seen face on, not at a grazing angle.

    xyz (N, 3) cloud-frame block points; a grid point needs `min_clearance_m` of free space around it and
    at least `min_ceiling_points` ceiling points inside its footprint. Returns (cameras, their grid info)."""
    eye_z = floor_z + eye_share * (ceiling_z - floor_z)
    dist_up = max(0.3, ceiling_z - eye_z)
    half_w = dist_up * math.tan(math.radians(fov_deg) / 2)
    half_h = half_w * height / width
    step_x, step_y = 2 * half_h * overlap, 2 * half_w * overlap
    shape = np.maximum(1, np.ceil((hi[:2] - lo[:2]) / cell_m).astype(int))
    counts = np.zeros(shape, np.int64)
    sl = xyz[np.abs(xyz[:, 2] - eye_z) <= 0.6]
    if len(sl):
        ij = np.clip(((sl[:, :2] - lo[:2]) / cell_m).astype(int), 0, shape - 1)
        np.add.at(counts, (ij[:, 0], ij[:, 1]), 1)
    free = ndimage.distance_transform_edt(np.pad(counts < 3, 1, constant_values=False))[1:-1, 1:-1] * cell_m
    top = xyz[xyz[:, 2] >= ceiling_z - 0.4]
    nx = max(1, int(math.ceil((hi[0] - lo[0]) / step_x)))
    ny = max(1, int(math.ceil((hi[1] - lo[1]) / step_y)))
    while nx * ny > max_looks:
        step_x, step_y = step_x * 1.05, step_y * 1.05
        nx = max(1, int(math.ceil((hi[0] - lo[0]) / step_x)))
        ny = max(1, int(math.ceil((hi[1] - lo[1]) / step_y)))
    xs = lo[0] + (hi[0] - lo[0]) * (np.arange(nx) + 0.5) / nx
    ys = lo[1] + (hi[1] - lo[1]) * (np.arange(ny) + 0.5) / ny
    up_s = sim.rotation.T @ np.array([0.0, 0.0, 1.0])
    x_s = sim.rotation.T @ np.array([1.0, 0.0, 0.0])
    cams, info = [], []
    for x in xs:
        for y in ys:
            i0, j0 = ((np.array([x, y]) - lo[:2]) / cell_m).astype(int)
            r = int(0.5 * min(step_x, step_y) / cell_m)
            a0, a1 = max(0, i0 - r), min(shape[0], i0 + r + 1)
            b0, b1 = max(0, j0 - r), min(shape[1], j0 + r + 1)
            win = free[a0:a1, b0:b1]
            if win.size == 0 or win.max() < min_clearance_m:
                continue
            ii, jj = np.nonzero(win >= min_clearance_m)
            d2 = (ii + a0 - i0) ** 2 + (jj + b0 - j0) ** 2
            k = int(np.argmin(d2))
            xy = lo[:2] + (np.array([ii[k] + a0, jj[k] + b0]) + 0.5) * cell_m
            inside = (np.abs(top[:, 0] - xy[0]) <= half_h) & (np.abs(top[:, 1] - xy[1]) <= half_w)
            if int(inside.sum()) < min_ceiling_points:
                continue
            eye_s = sim.to_splat(np.array([[xy[0], xy[1], eye_z]]))[0]
            cams.append(cameras.look_at(eye_s, eye_s + up_s, up=x_s, width=width, height=height, fov_deg=fov_deg))
            info.append({"eye": [float(xy[0]), float(xy[1]), float(eye_z)], "ceiling_points": int(inside.sum())})
            if len(cams) >= max_looks:
                return cams, info
    return cams, info


def initial_looks(xyz_block: np.ndarray, lo: np.ndarray, hi: np.ndarray, floor_z: float, ceiling_z: float,
                  sim: Similarity, *, width: int, height: int, fov_deg: float, around: int, up_looks: int,
                  max_stations: int, ceiling: bool = False,
                  ceiling_per_station: int = 4) -> tuple[list[Camera], list[dict]]:
    """The initial looks of a job and the stations they come from (with `ceiling`, also the straight-up
    looks of `ceiling_looks`, ceiling_per_station of them for each station, at least max_stations); falls back
    to `cameras.initial_looks`
    around the block when it has no free interior space (a scan of an object from outside)."""
    eye_z = floor_z + 0.55 * (ceiling_z - floor_z)
    stations = free_stations(xyz_block, lo, hi, eye_z, max_stations=max_stations)
    looks: list[Camera] = []
    info = []
    for s, (eye, clearance) in enumerate(stations):
        cams = station_looks(eye, sim, width, height, fov_deg, around, up_looks, phase_deg=30.0 * s)
        looks.extend(cams)
        info.append({"eye": eye.tolist(), "clearance_m": clearance, "looks": len(cams)})
    if looks and ceiling:
        up_cams, up_info = ceiling_looks(xyz_block, lo, hi, floor_z, ceiling_z, sim, width, height, fov_deg,
                                         max_looks=ceiling_per_station * max(max_stations, len(stations)))
        looks.extend(up_cams)
        info.extend({"mode": "ceiling", **u, "looks": 1} for u in up_info)
    if not looks:
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cs = sim.to_splat(corners)
        up_s = sim.rotation.T @ np.array([0.0, 0.0, 1.0])
        looks = cameras.initial_looks(cs.min(axis=0), cs.max(axis=0), width, height, fov_deg, max(1, around),
                                      up=up_s, mode="exterior")
        info.append({"mode": "exterior", "looks": len(looks)})
    return looks, info
