"""Point clouds: the `PointCloud` arrays and `read_cloud` for PLY, PCD, LAS/LAZ and E57 files.

Every point of the file is kept, in file order (a labelled output must list every input point); points
without a usable position (NaN/inf coordinates, E57 invalid state) are flagged in `valid` and counted in
`dropped`, never removed. Formats: PLY ('vertex' x y z, optional red/green/blue and an intensity-like scalar),
PCD (ASCII, binary, binary_compressed; packed rgb; VIEWPOINT kept out of the coordinates, as PCL does),
LAS/LAZ (scaled coordinates, 16-bit colour reduced to 8 bits), E57 (every scan with its pose applied, in file
order; colour and intensity only when every scan has them).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asbuilt.core.errors import DataError

from . import _ply
from .pcd import read_pcd, unpack_rgb

CLOUD_SUFFIXES = (".ply", ".pcd", ".las", ".laz", ".e57")
_INTENSITY_NAMES = ("intensity", "scalar_intensity", "scalar_Intensity", "Intensity", "reflectance",
                    "scalar_Reflectance", "remission")


@dataclass(frozen=True, eq=False)
class PointCloud:
    """N points in file order.

    xyz (N, 3) float64 metres (NaN where the file has none); rgb (N, 3) uint8 or None;
    intensity (N,) float32 (the file's own scale) or None; valid (N,) bool, False for points without a
    finite position; source: the file read; dropped: counts of points flagged invalid, by reason;
    grid: (height, width) for organised clouds (point i is row i // width, column i % width), else None.
    """

    xyz: np.ndarray
    rgb: np.ndarray | None = None
    intensity: np.ndarray | None = None
    valid: np.ndarray | None = None
    source: str = ""
    dropped: dict[str, int] = field(default_factory=dict)
    grid: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        n = self.xyz.shape[0]
        if self.xyz.ndim != 2 or self.xyz.shape[1] != 3:
            raise ValueError(f"PointCloud.xyz has shape {self.xyz.shape}, expected (N, 3)")
        if self.valid is None:
            object.__setattr__(self, "valid", np.isfinite(self.xyz).all(axis=1))
        for name, shape in (("rgb", (n, 3)), ("intensity", (n,)), ("valid", (n,))):
            arr = getattr(self, name)
            if arr is not None and arr.shape != shape:
                raise ValueError(f"PointCloud.{name} has shape {arr.shape}, expected {shape}")

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def valid_xyz(self) -> np.ndarray:
        """(M, 3) float64 positions of the valid points only, in file order."""
        return self.xyz[self.valid]


def read_cloud(path: str | os.PathLike) -> PointCloud:
    """Read a point cloud by extension (.ply, .pcd, .las, .laz, .e57); DataError naming file and problem."""
    path = Path(path)
    suffix = path.suffix.lower()
    readers = {".ply": _read_ply, ".pcd": _read_pcd, ".las": _read_las, ".laz": _read_las, ".e57": _read_e57}
    if suffix not in readers:
        raise DataError(path, f"unknown point cloud extension {path.suffix!r}; expected one of "
                              f"{', '.join(CLOUD_SUFFIXES)}")
    if not path.is_file():
        raise DataError(path, "file does not exist")
    return readers[suffix](path)


def _finish(path: Path, xyz: np.ndarray, rgb, intensity, *, invalid_state: np.ndarray | None = None,
            grid: tuple[int, int] | None = None) -> PointCloud:
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    n = xyz.shape[0]
    if n == 0:
        raise DataError(path, "point cloud has zero points")
    finite = np.isfinite(xyz).all(axis=1)
    valid = finite.copy()
    dropped: dict[str, int] = {}
    if (~finite).any():
        dropped["non_finite"] = int((~finite).sum())
    if invalid_state is not None:
        flagged = finite & invalid_state
        if flagged.any():
            dropped["invalid_state"] = int(flagged.sum())
        valid &= ~invalid_state
    if not valid.any():
        raise DataError(path, f"point cloud has no valid points ({n} points, all flagged: {dropped})")
    if rgb is not None:
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if intensity is not None:
        intensity = np.ascontiguousarray(intensity, dtype=np.float32)
    return PointCloud(xyz=xyz, rgb=rgb, intensity=intensity, valid=valid, source=str(path), dropped=dropped,
                      grid=grid)


def _to_uint8(channels: list[np.ndarray]) -> np.ndarray:
    """Colour channels of any numeric type -> (N, 3) uint8 (floats in [0, 1] or 16-bit values rescaled)."""
    c = np.stack([np.asarray(ch) for ch in channels], axis=1)
    if c.dtype.kind == "f":
        finite = c[np.isfinite(c)]
        peak = float(finite.max()) if finite.size else 0.0
        scaled = c * 255.0 if peak <= 1.0 else c
        return np.clip(np.nan_to_num(scaled), 0, 255).round().astype(np.uint8)
    if c.dtype.itemsize > 1 and c.size and int(c.max()) > 255:
        return (c.astype(np.uint32) >> 8).clip(0, 255).astype(np.uint8)
    return c.clip(0, 255).astype(np.uint8)


def _read_ply(path: Path) -> PointCloud:
    header = _ply.read_header(path)
    el = header.element("vertex")
    if el is None:
        raise DataError(path, "PLY has no 'vertex' element")
    names = el.names()
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise DataError(path, f"PLY vertex element lacks {', '.join(missing)}")
    if el.count == 0:
        raise DataError(path, "point cloud has zero points")
    v = _ply.read_element(path, header, "vertex")
    xyz = np.stack([v[c].astype(np.float64) for c in "xyz"], axis=1)
    rgb = None
    for trio in (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue")):
        if all(t in names for t in trio):
            rgb = _to_uint8([v[t] for t in trio])
            break
    inten = next((v[k] for k in _INTENSITY_NAMES if k in names), None)
    return _finish(path, xyz, rgb, inten)


def _read_pcd(path: Path) -> PointCloud:
    h, fields = read_pcd(path)
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise DataError(path, f"PCD has no field {', '.join(missing)}")
    if h.points == 0:
        raise DataError(path, "point cloud has zero points")
    xyz = np.stack([fields[c].astype(np.float64) for c in "xyz"], axis=1)
    rgb = None
    for key in ("rgb", "rgba"):
        if key in fields:
            rgb = unpack_rgb(fields[key])
            break
    if rgb is None and all(k in fields for k in ("r", "g", "b")):
        rgb = _to_uint8([fields[k] for k in ("r", "g", "b")])
    inten = next((fields[k] for k in ("intensity", "reflectance") if k in fields), None)
    grid = (h.height, h.width) if h.height > 1 else None
    return _finish(path, xyz, rgb, inten, grid=grid)


def _read_las(path: Path) -> PointCloud:
    import laspy

    try:
        las = laspy.read(str(path))
    except laspy.errors.LaspyException as exc:
        raise DataError(path, f"unreadable LAS/LAZ: {exc}") from exc
    except (OSError, ValueError, EOFError) as exc:
        raise DataError(path, f"unreadable or truncated LAS/LAZ: {exc}") from exc
    n = len(las.points)
    if n != las.header.point_count:
        raise DataError(path, f"truncated LAS/LAZ: header promises {las.header.point_count} points, found {n}")
    xyz = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    dims = set(las.point_format.dimension_names)
    rgb = None
    if {"red", "green", "blue"} <= dims:
        rgb = _to_uint8([np.asarray(las.red), np.asarray(las.green), np.asarray(las.blue)])
    inten = np.asarray(las.intensity) if "intensity" in dims else None
    return _finish(path, xyz, rgb, inten)


def _read_e57(path: Path) -> PointCloud:
    import pye57

    try:
        e57 = pye57.E57(str(path))
    except Exception as exc:  # libE57 raises its own untyped exceptions
        raise DataError(path, f"unreadable E57: {exc}") from exc
    try:
        parts = [_e57_scan(path, e57, i) for i in range(e57.scan_count)]
    except DataError:
        raise
    except Exception as exc:
        raise DataError(path, f"unreadable E57 scan data: {exc}") from exc
    finally:
        e57.close()
    if not parts:
        raise DataError(path, "E57 file holds no scans")
    xyz = np.concatenate([p[0] for p in parts])
    rgb = np.concatenate([p[1] for p in parts]) if all(p[1] is not None for p in parts) else None
    inten = np.concatenate([p[2] for p in parts]) if all(p[2] is not None for p in parts) else None
    state = np.concatenate([p[3] for p in parts])
    return _finish(path, xyz, rgb, inten, invalid_state=state)


def _e57_scan(path: Path, e57, index: int):
    """One E57 scan in the file frame (its pose applied): xyz, rgb, intensity, invalid state."""
    header = e57.get_header(index)
    raw = e57.read_scan_raw(index)
    if all(k in raw for k in ("cartesianX", "cartesianY", "cartesianZ")):
        local = np.stack([raw["cartesianX"], raw["cartesianY"], raw["cartesianZ"]], axis=1).astype(np.float64)
        state_key = "cartesianInvalidState"
    elif all(k in raw for k in ("sphericalRange", "sphericalAzimuth", "sphericalElevation")):
        r = raw["sphericalRange"].astype(np.float64)
        az = raw["sphericalAzimuth"].astype(np.float64)
        el = raw["sphericalElevation"].astype(np.float64)
        local = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], axis=1)
        state_key = "sphericalInvalidState"
    else:
        raise DataError(path, f"E57 scan {index} has neither cartesian nor spherical coordinates")
    n = local.shape[0]
    state = raw[state_key] != 0 if state_key in raw else np.zeros(n, bool)
    rot = np.asarray(header.rotation_matrix, dtype=np.float64)
    trans = np.asarray(header.translation, dtype=np.float64)
    xyz = local @ rot.T + trans
    rgb = None
    if all(k in raw for k in ("colorRed", "colorGreen", "colorBlue")):
        chans = [raw[k].astype(np.float64) for k in ("colorRed", "colorGreen", "colorBlue")]
        top = max(float(c.max()) for c in chans) if n else 0.0
        scale = 255.0 / top if top > 255 else 1.0
        rgb = np.clip(np.stack(chans, axis=1) * scale, 0, 255).round().astype(np.uint8)
    inten = raw["intensity"].astype(np.float32) if "intensity" in raw else None
    return xyz, rgb, inten, state
