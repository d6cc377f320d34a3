"""Pipes end where they pass through a wall: crossings of a wall the scan shows standing around the pipe, and
pipe instances cut there (an as-built model counts a run on each side of a wall as a pipe of its own)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lifting import pipe_axis


@dataclass(frozen=True)
class WallSettings:
    """What makes a plane a wall at the place a pipe crosses it (metres unless said)."""

    face_m: float = 0.03
    """Scan points this close to the plane are its face."""
    reach_m: float = 0.3
    """Face points are counted this far from the crossing."""
    clear_m: float = 0.03
    """Face points above and below the pipe lie at least its radius and this from its axis."""
    min_points: int = 3
    """Face points needed above and below the pipe (a spurious plane through the ceiling has none below)."""
    min_piece: int = 3
    """Fewest points of a piece cut off on the far side of a wall."""
    thickness_m: float = 0.3
    """Crossings of a wall's two faces closer than this along a pipe are one cut, halfway between them."""


def wall_planes(planes: np.ndarray) -> np.ndarray:
    """The walls (W, 4) among site planes (P, 4) with unit normals: the planes standing upright."""
    planes = np.asarray(planes, float).reshape(-1, 4)
    return planes[np.abs(planes[:, 2]) < 0.5]


def wall_crossings(xyz: np.ndarray, walls: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float,
                   s: WallSettings = WallSettings()) -> list[float]:
    """Fractions f in (0, 1), sorted, where the segment a + f (b - a) passes through one of the (W, 4) wall planes
    (unit normals) and scan points xyz (N, 3) lie in that plane's face above and below it within reach_m of the
    crossing: a wall stands there, not a plane that only a ceiling or a low partition spans. Metres."""
    walls = np.asarray(walls, float).reshape(-1, 4)
    a, b = np.asarray(a, float), np.asarray(b, float)
    sa, sb = walls[:, :3] @ a + walls[:, 3], walls[:, :3] @ b + walls[:, 3]
    out = []
    for w, da, db in zip(walls, sa, sb):
        if da * db >= 0:
            continue
        f = float(da / (da - db))
        x = a + f * (b - a)
        box = np.nonzero((np.abs(xyz - x) <= s.reach_m).all(1))[0]
        p = xyz[box]
        face = np.abs(p @ w[:3] + w[3]) <= s.face_m
        up = np.array([0.0, 0.0, 1.0]) - w[2] * w[:3]
        if np.linalg.norm(up) < 1e-6:
            continue
        h = (p[face] - x) @ (up / np.linalg.norm(up))
        clear = radius + s.clear_m
        if (h >= clear).sum() >= s.min_points and (h <= -clear).sum() >= s.min_points:
            out.append(f)
    return sorted(out)


def wall_sides(xyz: np.ndarray, points: np.ndarray, walls: np.ndarray,
               s: WallSettings = WallSettings()) -> tuple[np.ndarray, list[np.ndarray]]:
    """Which side of the walls its pipe passes through each of (K, 3) pipe points lies on: (K,) piece numbers
    0.. in order along the pipe's axis (all 0 when it crosses no wall) and the (3,) metre point of each cut, one
    per wall (`wall_crossings` of its two faces taken together). xyz (N, 3) the scan, walls (W, 4)."""
    walls = np.asarray(walls, float).reshape(-1, 4)
    if len(points) < 2 or not len(walls):
        return np.zeros(len(points), int), []
    c, d, t0, t1, radius = pipe_axis(points)
    cuts = wall_crossings(xyz, walls, c + t0 * d, c + t1 * d, radius, s)
    if not cuts:
        return np.zeros(len(points), int), []
    at = _one_per_wall(np.asarray(cuts) * (t1 - t0) + t0, s.thickness_m)
    return np.searchsorted(at, (points - c) @ d), [c + v * d for v in at]


def cut_at_walls(imap, xyz: np.ndarray, walls: np.ndarray, *, min_points: int = 10,
                 s: WallSettings = WallSettings()) -> list[dict]:
    """Pipe instances of at least min_points points that run through a wall (`wall_sides`) are cut there: each
    far side of at least min_piece points becomes a pipe of its own with a copy of the evidence, the side with
    most points keeps the id. xyz (N, 3) metres, walls (W, 4); returns {"pipe", "piece", "points", "at"} per
    piece cut off."""
    out: list[dict] = []
    for i in [i for i, inst in imap.instances.items() if inst.label == "pipe"]:
        idx = imap.points_of(i)
        if len(idx) < min_points:
            continue
        side, at = wall_sides(xyz, xyz[idx], walls, s)
        if not at:
            continue
        sizes = np.bincount(side, minlength=len(at) + 1)
        keep = int(np.argmax(sizes))
        for k in range(len(at) + 1):
            if k == keep or sizes[k] < s.min_piece:
                continue
            new = imap.split_off(i, idx[side == k])
            out.append({"pipe": int(i), "piece": int(new), "points": int(sizes[k]),
                        "at": [round(float(v), 4) for v in at[k - 1 if k > keep else k]]})
    return out


def _one_per_wall(t: np.ndarray, thickness_m: float) -> np.ndarray:
    """Sorted axis positions t (K,) with each run of positions closer than thickness_m (a wall's two faces)
    replaced by its middle (metres)."""
    groups: list[list[float]] = []
    for v in np.sort(t):
        if groups and v - groups[-1][0] < thickness_m:
            groups[-1].append(float(v))
        else:
            groups.append([float(v)])
    return np.array([0.5 * (g[0] + g[-1]) for g in groups])
