"""Plane fitting by RANSAC in numpy, seeded, so that the same points always give the same plane."""

from __future__ import annotations

import numpy as np


def ransac_plane(points: np.ndarray, tol_m: float, *, iterations: int = 300, seed: int = 0,
                 sample: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """The plane (a, b, c, d) with unit normal that most of the (N, 3) metre points lie within tol_m of, and the
    indices (K,) of those inliers. Hypotheses come from seeded triples; they are scored on at most `sample`
    points and the best one is refitted by least squares on all its inliers. Fewer than 3 points: no inliers."""
    pts = np.asarray(points, float)
    if len(pts) < 3:
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(0, np.int64)
    rng = np.random.default_rng(seed)
    probe = pts if len(pts) <= sample else pts[rng.choice(len(pts), sample, replace=False)]
    tri = pts[rng.integers(0, len(pts), (iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    if not ok.any():
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(0, np.int64)
    n = n[ok] / norm[ok, None]
    d = -np.einsum("ij,ij->i", n, tri[ok, 0])
    counts = np.zeros(len(n), np.int64)
    for start in range(0, len(n), 64):
        counts[start:start + 64] = (np.abs(probe @ n[start:start + 64].T + d[start:start + 64]) <= tol_m).sum(axis=0)
    best = int(np.argmax(counts))
    plane = np.append(n[best], d[best])
    for _ in range(2):
        inl = np.nonzero(np.abs(pts @ plane[:3] + plane[3]) <= tol_m)[0]
        if len(inl) < 3:
            break
        c = pts[inl].mean(axis=0)
        normal = np.linalg.svd(pts[inl] - c, full_matrices=False)[2][2]
        plane = np.append(normal, -normal @ c)
    inl = np.nonzero(np.abs(pts @ plane[:3] + plane[3]) <= tol_m)[0]
    return plane, inl.astype(np.int64)
