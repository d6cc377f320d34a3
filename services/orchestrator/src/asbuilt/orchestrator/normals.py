"""Rendered normals: each Gaussian's normal (its shortest scale axis), turned toward a camera in camera frame,
composited by the renderer as attribute channels and normalised per pixel for the segmenter."""

from __future__ import annotations

import numpy as np

NORMAL_CHANNELS = ["normal_x", "normal_y", "normal_z"]
"""Attribute names of the three camera-frame normal channels."""


def gaussian_normals(quats_wxyz: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) float32 of Gaussians: the rotation's column along the smallest of the (N, 3) scales.

    quats_wxyz (N, 4) unit quaternions w, x, y, z (rotation local → splat frame)."""
    q = np.asarray(quats_wxyz, np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    cols = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=1),
        np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], axis=1),
        np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)
    k = np.argmin(np.asarray(scales), axis=1)
    return cols[np.arange(len(q)), k].astype(np.float32)


def camera_normals(normals: np.ndarray, means: np.ndarray, world_to_camera: np.ndarray) -> np.ndarray:
    """Per-Gaussian normals (N, 3) float32 in camera frame (OpenCV axes), each turned to face the camera.

    normals, means (N, 3) in the camera's world frame; world_to_camera (4, 4)."""
    T = np.asarray(world_to_camera, np.float64)
    R, t = T[:3, :3], T[:3, 3]
    n_cam = np.asarray(normals, np.float64) @ R.T
    p_cam = np.asarray(means, np.float64) @ R.T + t
    away = np.einsum("ij,ij->i", n_cam, p_cam) > 0
    n_cam[away] *= -1.0
    return n_cam.astype(np.float32)


def pixel_normals(attributes: np.ndarray, alpha: np.ndarray, *, min_alpha: float = 0.5,
                  min_norm: float = 0.3) -> np.ndarray:
    """Unit camera-frame normals (H, W, 3) float32 from composited normal channels (H, W, 3) and alpha (H, W);
    zero where the pixel is mostly empty or its Gaussians' normals disagree (short composited vector)."""
    a = np.asarray(attributes, np.float32)
    al = np.maximum(np.asarray(alpha, np.float32), 1e-6)[..., None]
    n = a / al
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    good = (alpha[..., None] >= min_alpha) & (norm >= min_norm) & np.isfinite(norm)
    return np.where(good, n / np.maximum(norm, 1e-6), 0.0).astype(np.float32)
