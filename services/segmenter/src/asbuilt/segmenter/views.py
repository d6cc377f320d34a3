"""Validated views to segment: checks a SegmentRequest's arrays and derives camera-frame normals from depth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asbuilt.core.errors import InputError
from asbuilt.core.messages.masks import SegmentRequest

MIN_SIDE_PX = 8
MAX_SIDE_PX = 16384


@dataclass(frozen=True)
class View:
    """One view ready for a backend.

    rgb (H, W, 3) uint8; depth_m (H, W) float32 metres along the optical axis or None;
    normals (H, W, 3) float32 unit camera-frame normals facing the camera, or None;
    valid (H, W) bool: pixels with usable geometry (all True without depth); K (3, 3) float64 pixels or None;
    granularity: "objects" or "parts", as the request asked (SegmentRequest)."""

    rgb: np.ndarray
    depth_m: np.ndarray | None
    normals: np.ndarray | None
    valid: np.ndarray
    K: np.ndarray | None
    granularity: str = "objects"

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])


def _check_array(name: str, arr: np.ndarray, dtype: type, shape: tuple[int | None, ...]) -> None:
    if not isinstance(arr, np.ndarray):
        raise InputError(f"{name} must be a numpy array, got {type(arr).__name__}")
    if arr.dtype != np.dtype(dtype):
        raise InputError(f"{name} must be {np.dtype(dtype).name}, got {arr.dtype.name}", detail={"field": name})
    if arr.ndim != len(shape) or any(want is not None and got != want for got, want in zip(arr.shape, shape)):
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name} must have shape {want}, got {tuple(arr.shape)}", detail={"field": name})


def normals_from_depth(depth_m: np.ndarray, K: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame unit normals (H, W, 3) float32 from depth (H, W) metres and intrinsics K (3, 3).

    Central differences of the back-projected points; normals point towards the camera; pixels whose
    differences touch invalid depth get the one-sided difference, or NaN when neither side is valid."""
    h, w = depth_m.shape
    if valid is None:
        valid = np.isfinite(depth_m) & (depth_m > 0)
    z = np.where(valid, depth_m, 0.0).astype(np.float32)
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    u = (np.arange(w, dtype=np.float32) - cx) / fx
    v = (np.arange(h, dtype=np.float32) - cy) / fy
    pts = np.empty((h, w, 3), np.float32)
    pts[..., 0] = z * u[None, :]
    pts[..., 1] = z * v[:, None]
    pts[..., 2] = z
    du = _diff(pts, valid, axis=1)
    dv = _diff(pts, valid, axis=0)
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    ok = valid & (norm[..., 0] > 0) & np.isfinite(norm[..., 0])
    n = np.where(ok[..., None], n / np.where(norm > 0, norm, 1.0), np.nan)
    flip = np.einsum("hwc,hwc->hw", n, pts) > 0
    n[flip] *= -1.0
    return n.astype(np.float32)


def _diff(pts: np.ndarray, valid: np.ndarray, axis: int) -> np.ndarray:
    """Central difference of pts along `axis` (image axis 0 or 1), one-sided where a neighbour is invalid."""
    fwd = np.zeros_like(pts)
    bwd = np.zeros_like(pts)
    vf = np.zeros_like(valid)
    vb = np.zeros_like(valid)
    if axis == 1:
        fwd[:, :-1] = pts[:, 1:] - pts[:, :-1]
        vf[:, :-1] = valid[:, 1:] & valid[:, :-1]
        bwd[:, 1:] = pts[:, 1:] - pts[:, :-1]
        vb[:, 1:] = valid[:, 1:] & valid[:, :-1]
    else:
        fwd[:-1] = pts[1:] - pts[:-1]
        vf[:-1] = valid[1:] & valid[:-1]
        bwd[1:] = pts[1:] - pts[:-1]
        vb[1:] = valid[1:] & valid[:-1]
    both = (vf & vb)[..., None]
    out = np.where(both, 0.5 * (fwd + bwd), np.where(vf[..., None], fwd, np.where(vb[..., None], bwd, 0.0)))
    return out


def view_from_request(req: SegmentRequest) -> View:
    """Check a request and build its View; raises InputError naming the field and the problem."""
    rgb = req.rgb
    _check_array("rgb", rgb, np.uint8, (None, None, 3))
    h, w = rgb.shape[:2]
    if not (MIN_SIDE_PX <= h <= MAX_SIDE_PX and MIN_SIDE_PX <= w <= MAX_SIDE_PX):
        raise InputError(f"rgb must be {MIN_SIDE_PX}..{MAX_SIDE_PX} px on each side, got {w}x{h}")
    K = None
    if req.camera is not None:
        if (req.camera.width, req.camera.height) != (w, h):
            raise InputError(
                f"camera is {req.camera.width}x{req.camera.height} but rgb is {w}x{h}", detail={"field": "camera"}
            )
        K = req.camera.K_array
    depth = None
    valid = np.ones((h, w), bool)
    if req.depth_m is not None:
        depth = req.depth_m
        _check_array("depth_m", depth, np.float32, (h, w))
        valid = np.isfinite(depth) & (depth > 0)
    normals = None
    if req.normals is not None:
        if depth is None:
            raise InputError("normals were given without depth_m; send depth_m with them", detail={"field": "normals"})
        _check_array("normals", req.normals, np.float32, (h, w, 3))
        norm = np.linalg.norm(req.normals, axis=-1)
        good = np.isfinite(norm) & (norm > 1e-6)
        normals = np.where(good[..., None], req.normals / np.where(good, norm, 1.0)[..., None], np.nan).astype(np.float32)
        valid &= good
    elif depth is not None and K is not None:
        normals = normals_from_depth(depth, K, valid)
        valid &= np.isfinite(normals[..., 0])
    return View(rgb=np.ascontiguousarray(rgb), depth_m=depth, normals=normals, valid=valid, K=K,
                granularity=req.granularity)
