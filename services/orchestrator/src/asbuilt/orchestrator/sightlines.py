"""Line of sight through the scan: voxel occupancy of the cloud, and a camera position that sees a target
instead of the wall in front of it."""

from __future__ import annotations

import math

import numpy as np


_NEIGHBOURS = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], float)
"""Offsets (27, 3) of a voxel and its neighbours, in cells."""


class Occupancy:
    """Voxels of the scan (cloud frame, `cell_m` metres) holding at least `min_points` points."""

    def __init__(self, xyz: np.ndarray, cell_m: float = 0.1, min_points: int = 2) -> None:
        pts = xyz[np.isfinite(xyz).all(axis=1)]
        self.cell_m = float(cell_m)
        self.lo = pts.min(axis=0) - cell_m if len(pts) else np.zeros(3)
        keys, counts = np.unique(self._keys(pts), return_counts=True)
        self.keys = np.sort(keys[counts >= min_points])

    def _keys(self, pts: np.ndarray) -> np.ndarray:
        v = np.floor((np.asarray(pts, float).reshape(-1, 3) - self.lo) / self.cell_m).astype(np.int64)
        v = np.clip(v, 0, (1 << 20) - 1)
        return (v[:, 0] << 40) | (v[:, 1] << 20) | v[:, 2]

    def occupied(self, pts: np.ndarray) -> np.ndarray:
        """(M,) bool: which of the (M, 3) points fall in an occupied voxel."""
        k = self._keys(pts)
        if len(self.keys) == 0:
            return np.zeros(len(k), bool)
        i = np.clip(np.searchsorted(self.keys, k), 0, len(self.keys) - 1)
        return self.keys[i] == k

    def clear(self, eye: np.ndarray, target: np.ndarray, keep_out_m: float) -> bool:
        """True when the segment from `eye` to within `keep_out_m` of `target` (metres) crosses no occupied voxel
        (its first 0.1 m, where the camera stands, is not tested)."""
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        length = float(np.linalg.norm(target - eye)) - keep_out_m
        if length <= 0.1:
            return True
        s = np.arange(0.1, length, 0.5 * self.cell_m)
        pts = eye + (target - eye) / np.linalg.norm(target - eye) * s[:, None]
        return not bool(self.occupied(pts).any())

    def free_around(self, p: np.ndarray) -> bool:
        """True when the voxel of `p` and its 26 neighbours are empty (room for a camera)."""
        return not bool(self.occupied(np.asarray(p, float) + _NEIGHBOURS * self.cell_m).any())


def clear_eye(occ: Occupancy, eye: np.ndarray, target: np.ndarray, keep_out_m: float,
              lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> np.ndarray | None:
    """`eye` when it sees `target` past the scan, else the nearest clear alternative: the eye turned about the
    vertical through the target in 30° steps, at the same then at 0.7 and 0.45 of the distance (never closer
    than keep_out_m + 0.2); None when no such position is in free space (and inside lo..hi when given).

    eye, target (3,) cloud-frame metres, z up."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)

    def ok(p: np.ndarray) -> bool:
        if lo is not None and hi is not None and not bool(np.all((p >= lo) & (p <= hi))):
            return False
        return occ.free_around(p) and occ.clear(p, target, keep_out_m)

    if occ.clear(eye, target, keep_out_m):
        return eye
    rel = eye - target
    for factor in (1.0, 0.7, 0.45):
        r = rel * factor
        if np.linalg.norm(r) < keep_out_m + 0.2:
            r = r / max(1e-9, float(np.linalg.norm(r))) * (keep_out_m + 0.2)
        for deg in (0, 30, -30, 60, -60, 90, -90, 120, -120, 150, -150, 180):
            if deg == 0 and factor == 1.0:
                continue
            a = math.radians(deg)
            c, s = math.cos(a), math.sin(a)
            p = target + np.array([c * r[0] - s * r[1], s * r[0] + c * r[1], r[2]])
            if ok(p):
                return p
    return None
