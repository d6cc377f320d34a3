"""Pinhole camera: intrinsics K (3x3, pixels) and world_to_camera (4x4, OpenCV axes: x right, y down, z forward)."""

from __future__ import annotations

import numpy as np
from pydantic import field_validator, model_validator

from .base import Message


class Camera(Message):
    """A pinhole camera; every view the system renders is stored as one of these."""

    width: int
    height: int
    K: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    world_to_camera: tuple[
        tuple[float, float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float, float],
    ]
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @field_validator("K", "world_to_camera", mode="before")
    @classmethod
    def _as_tuples(cls, v: object) -> object:
        arr = np.asarray(v, dtype=float)
        return tuple(tuple(float(x) for x in row) for row in arr)

    @model_validator(mode="after")
    def _check(self) -> "Camera":
        if not (0 < self.width <= 16384 and 0 < self.height <= 16384):
            raise ValueError(f"image size must be 1..16384 px, got {self.width}x{self.height}")
        K = np.asarray(self.K)
        T = np.asarray(self.world_to_camera)
        if not (np.isfinite(K).all() and np.isfinite(T).all()):
            raise ValueError("camera K and world_to_camera must be finite (no NaN or inf)")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("focal lengths K[0][0] and K[1][1] must be positive")
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("world_to_camera must have last row [0, 0, 0, 1]")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise ValueError("world_to_camera rotation must be orthonormal and right-handed")
        if not all(0.0 <= c <= 1.0 for c in self.background):
            raise ValueError("background must be RGB in 0..1")
        return self

    @property
    def K_array(self) -> np.ndarray:
        """Intrinsics as a (3, 3) float64 array."""
        return np.asarray(self.K, dtype=np.float64)

    @property
    def world_to_camera_array(self) -> np.ndarray:
        """World-to-camera as a (4, 4) float64 array."""
        return np.asarray(self.world_to_camera, dtype=np.float64)

    @property
    def world_from_camera(self) -> np.ndarray:
        """Camera-to-world (4, 4) float64."""
        return np.linalg.inv(self.world_to_camera_array)

    @property
    def position(self) -> np.ndarray:
        """Camera centre in world coordinates (3,) metres."""
        return self.world_from_camera[:3, 3]

    @property
    def forward(self) -> np.ndarray:
        """Optical axis (unit +z of the camera) in world coordinates (3,)."""
        return self.world_from_camera[:3, 2]
