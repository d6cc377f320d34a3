"""Class-agnostic mask sets with a score per mask, bit-packed for the bus."""

from __future__ import annotations

from typing import Literal

import numpy as np

from .base import Message, NDArray
from .camera import Camera


class MaskSet(Message):
    """M masks of a (height, width) view; `packed` (M, ceil(H*W/8)) uint8 bits, `scores` (M,) float32 in 0..1."""

    width: int
    height: int
    packed: NDArray
    scores: NDArray
    backend: str = ""

    @classmethod
    def from_dense(cls, masks: np.ndarray, scores: np.ndarray, backend: str = "") -> "MaskSet":
        """Pack (M, H, W) bool masks with their (M,) scores."""
        masks = np.asarray(masks, dtype=bool)
        if masks.ndim != 3:
            raise ValueError("masks must be (M, H, W)")
        m, h, w = masks.shape
        scores = np.asarray(scores, dtype=np.float32).reshape(-1)
        if scores.shape[0] != m:
            raise ValueError("one score per mask")
        if m and (scores.min() < 0 or scores.max() > 1 or not np.isfinite(scores).all()):
            raise ValueError("scores must be in 0..1")
        packed = np.packbits(masks.reshape(m, h * w), axis=1) if m else np.zeros((0, (h * w + 7) // 8), np.uint8)
        return cls(width=w, height=h, packed=packed, scores=scores, backend=backend)

    def dense(self) -> np.ndarray:
        """Unpack to (M, H, W) bool."""
        m = self.packed.shape[0]
        bits = np.unpackbits(self.packed, axis=1, count=self.width * self.height) if m else np.zeros((0, self.width * self.height), np.uint8)
        return bits.reshape(m, self.height, self.width).astype(bool)

    def __len__(self) -> int:
        return int(self.packed.shape[0])


class SegmentRequest(Message):
    """A view to segment: rgb (H, W, 3) uint8, depth_m (H, W) float32, optional normals (H, W, 3) float32 camera frame.

    granularity "objects" (default): one mask per object, with the backend's inferred joins and splits (a
    window's panes and sill as one, a row of panels parted at its joints); "parts": masks of what the image
    separates by itself, for callers that assemble objects on their own (the perception loop does in 3D)."""

    rgb: NDArray
    depth_m: NDArray | None = None
    normals: NDArray | None = None
    camera: Camera | None = None
    granularity: Literal["objects", "parts"] = "objects"
