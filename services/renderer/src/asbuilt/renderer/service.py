"""Renderer service logic: a scene cache (LRU by scan id) and the RENDER and ALIGN handlers (no bus here)."""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asbuilt.core.errors import InputError, NotFound
from asbuilt.core.messages import AlignRequest, AlignResult, RenderRequest, RenderResult, SceneRef

from .backend import RenderBackend


@dataclass(frozen=True, eq=False)
class LoadedScene:
    """A splat read from disk plus the backend's resident copy of it."""

    splat_path: str
    splat: object
    resident: object
    n: int


class SceneCache:
    """Loaded scenes by scan id, at most `size` of them, least recently used evicted first; thread-safe."""

    def __init__(self, backend: RenderBackend, size: int = 4) -> None:
        self.backend = backend
        self.size = size
        self._scenes: OrderedDict[str, LoadedScene] = OrderedDict()
        self._lock = threading.Lock()
        self.loads = 0

    def get(self, ref: SceneRef) -> LoadedScene:
        """The scene of `ref`, read and prepared on first use (or when its splat path changed)."""
        with self._lock:
            hit = self._scenes.get(ref.scan_id)
            if hit is not None and hit.splat_path == ref.splat_path:
                self._scenes.move_to_end(ref.scan_id)
                return hit
            scene = self._load(ref)
            self._scenes[ref.scan_id] = scene
            self._scenes.move_to_end(ref.scan_id)
            while len(self._scenes) > self.size:
                self._scenes.popitem(last=False)
            return scene

    def _load(self, ref: SceneRef) -> LoadedScene:
        from asbuilt.core.scene import read_splat

        path = Path(ref.splat_path)
        if not ref.splat_path or not path.is_file():
            raise NotFound(f"splat file of scan {ref.scan_id!r} not found: {ref.splat_path!r}")
        splat = read_splat(path)
        if len(splat) == 0:
            raise InputError(f"splat file {ref.splat_path} holds no Gaussians")
        self.loads += 1
        return LoadedScene(str(path), splat, self.backend.prepare(splat), len(splat))

    def __contains__(self, scan_id: str) -> bool:
        return scan_id in self._scenes


def check_attributes(req: RenderRequest, n: int) -> np.ndarray | None:
    """Validated (N, C) float32 attributes of a request, or None; InputError naming the problem."""
    if req.attributes is None:
        if req.attribute_names:
            raise InputError(f"attribute_names {req.attribute_names} given without attributes")
        return None
    a = np.asarray(req.attributes)
    if a.ndim != 2:
        raise InputError(f"attributes must be a 2-D (N, C) array, got shape {a.shape}")
    if a.shape[0] != n:
        raise InputError(f"attributes has {a.shape[0]} rows but the scene has {n} Gaussians")
    if req.attribute_names and len(req.attribute_names) != a.shape[1]:
        raise InputError(f"attributes has {a.shape[1]} channels but {len(req.attribute_names)} attribute_names")
    if not np.issubdtype(a.dtype, np.number) and a.dtype != np.bool_:
        raise InputError(f"attributes must be numeric, got dtype {a.dtype}")
    a = a.astype(np.float32)
    if not np.isfinite(a).all():
        raise InputError("attributes holds NaN or inf values")
    return a


class RendererService:
    """Handlers of the renderer: render a camera of a scene, align a scene's splat to its cloud."""

    def __init__(self, backend: RenderBackend, cache_size: int = 4, max_pixels: int = 4096 * 4096) -> None:
        self.backend = backend
        self.cache = SceneCache(backend, cache_size)
        self.max_pixels = max_pixels

    def render(self, req: RenderRequest) -> RenderResult:
        """RenderRequest -> RenderResult (rgb uint8 (H, W, 3), depth_m, alpha float32 (H, W), attributes
        (H, W, C) float32, max_weight_id (H, W) int32)."""
        cam = req.camera
        if cam.width * cam.height > self.max_pixels:
            raise InputError(f"image {cam.width}x{cam.height} exceeds the renderer's limit of {self.max_pixels} pixels")
        scene = self.cache.get(req.scene)
        attrs = check_attributes(req, scene.n)
        start = time.perf_counter()
        frame = self.backend.render(scene.resident, cam, attrs, want_ids=req.want_ids)
        elapsed = (time.perf_counter() - start) * 1000.0
        names = list(req.attribute_names) or ([f"attr_{i}" for i in range(attrs.shape[1])] if attrs is not None else [])
        return RenderResult(
            camera=cam,
            rgb=frame.rgb_uint8(),
            depth_m=frame.depth_m,
            alpha=frame.alpha,
            attributes=frame.attributes,
            attribute_names=names,
            max_weight_id=frame.max_weight_id,
            backend=self.backend.name,
            elapsed_ms=elapsed,
        )

    def align(self, req: AlignRequest) -> AlignResult:
        """Similarity transform from the scene's Gaussian centres to its point cloud (anchors optional)."""
        from asbuilt.core.scene import read_cloud

        if not req.scene.cloud_path:
            raise InputError(f"scan {req.scene.scan_id!r} names no cloud_path to align to")
        if not Path(req.scene.cloud_path).is_file():
            raise NotFound(f"cloud file of scan {req.scene.scan_id!r} not found: {req.scene.cloud_path!r}")
        scene = self.cache.get(req.scene)
        cloud = read_cloud(req.scene.cloud_path)
        xyz = cloud.valid_xyz
        if xyz.shape[0] == 0:
            raise InputError(f"cloud {req.scene.cloud_path} has no valid points")
        from asbuilt.core.align import align_splat_to_cloud

        anchors = list(req.anchors) or None
        return align_splat_to_cloud(np.asarray(scene.splat.means, dtype=np.float64), xyz, anchors=anchors)
