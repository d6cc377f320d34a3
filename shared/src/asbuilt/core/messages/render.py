"""Render and alignment requests and results exchanged with the renderer."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from .base import Message, NDArray
from .camera import Camera


class SceneRef(Message):
    """A scene on the shared data volume: the scan id caches it, the paths load it."""

    scan_id: str
    splat_path: str
    cloud_path: str = ""


class RenderRequest(Message):
    """Render one camera of a scene; `attributes` (N, C) float32 per-Gaussian values composited like colour."""

    scene: SceneRef
    camera: Camera
    attribute_names: list[str] = Field(default_factory=list)
    attributes: NDArray | None = None
    want_ids: bool = True


class RenderResult(Message):
    """Rendered frame: rgb (H, W, 3) uint8, depth_m (H, W) float32 expected depth, alpha (H, W) float32,
    attributes (H, W, C) float32, max_weight_id (H, W) int32 (-1 where no Gaussian contributes)."""

    camera: Camera
    rgb: NDArray
    depth_m: NDArray
    alpha: NDArray
    attributes: NDArray | None = None
    attribute_names: list[str] = Field(default_factory=list)
    max_weight_id: NDArray | None = None
    backend: str = ""
    elapsed_ms: float = 0.0


class AnchorPair(Message):
    """One correspondence: a point in the splat frame and the same point in the cloud frame."""

    splat: tuple[float, float, float]
    cloud: tuple[float, float, float]


class AlignRequest(Message):
    """Align a splat's Gaussian centres to a point cloud (similarity transform)."""

    scene: SceneRef
    anchors: list[AnchorPair] = Field(default_factory=list)


class AlignResult(Message):
    """Similarity transform splat → cloud: x_cloud = scale · R · x_splat + t; `matrix` the same as 4x4."""

    scale: float
    rotation: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    translation: tuple[float, float, float]
    matrix: tuple[tuple[float, ...], ...]
    rmse: float
    fitness: float
    method: Literal["anchors+icp", "auto+icp", "anchors", "auto", "identity"] | str
