"""Cheap upload checks: read only headers (plus file-size consistency) of splat and cloud files."""

from __future__ import annotations

import os
from pathlib import Path

from asbuilt.core.errors import DataError

from . import _ply
from .cloud import CLOUD_SUFFIXES
from .pcd import check_pcd_size, read_pcd_header
from .splat import _REST_TO_DEGREE, splat_header


def probe_splat(path: str | os.PathLike) -> dict:
    """Header facts of an INRIA 3DGS PLY: {"format": "ply", "encoding", "count", "sh_degree", "bytes"};
    DataError for a non-3DGS header, zero Gaussians or a binary body shorter than the header promises."""
    path = Path(path)
    header, el, _names, n_rest = splat_header(path)
    if el.count == 0:
        raise DataError(path, "splat has zero Gaussians")
    if el.has_list:
        raise DataError(path, "PLY 'vertex' element has list properties")
    _ply.check_binary_size(path, header, "vertex")
    return {"format": "ply", "encoding": header.format, "count": el.count, "sh_degree": _REST_TO_DEGREE[n_rest],
            "bytes": path.stat().st_size}


def probe_cloud(path: str | os.PathLike) -> dict:
    """Header facts of a point cloud file: {"format": "ply"|"pcd"|"las"|"laz"|"e57", "count", "bytes"};
    DataError for an unknown extension, a broken header, zero points or a body shorter than promised."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise DataError(path, f"unknown point cloud extension {path.suffix!r}; expected one of "
                              f"{', '.join(CLOUD_SUFFIXES)}")
    if not path.is_file():
        raise DataError(path, "file does not exist")
    fmt = suffix[1:]
    if fmt == "ply":
        count = _probe_ply(path)
    elif fmt == "pcd":
        h = read_pcd_header(path)
        if not all(c in h.fields for c in "xyz"):
            raise DataError(path, "PCD has no x, y, z fields")
        check_pcd_size(path, h)
        count = h.points
    elif fmt in ("las", "laz"):
        count = _probe_las(path, compressed=fmt == "laz")
    else:
        count = _probe_e57(path)
    if count == 0:
        raise DataError(path, "point cloud has zero points")
    return {"format": fmt, "count": int(count), "bytes": path.stat().st_size}


def _probe_ply(path: Path) -> int:
    header = _ply.read_header(path)
    el = header.element("vertex")
    if el is None:
        raise DataError(path, "PLY has no 'vertex' element")
    missing = [c for c in "xyz" if c not in el.names()]
    if missing:
        raise DataError(path, f"PLY vertex element lacks {', '.join(missing)}")
    _ply.check_binary_size(path, header, "vertex")
    return el.count


def _probe_las(path: Path, *, compressed: bool) -> int:
    import laspy

    try:
        with laspy.open(str(path)) as reader:
            h = reader.header
            count = int(h.point_count)
            offset = int(h.offset_to_point_data)
            record = int(h.point_format.size)
    except Exception as exc:  # laspy raises several unrelated exception types for a bad header
        raise DataError(path, f"unreadable LAS/LAZ header: {exc}") from exc
    size = path.stat().st_size
    if not compressed and size < offset + count * record:
        raise DataError(path, f"truncated LAS: {size} bytes, header needs {offset + count * record}")
    if compressed and count and size <= offset:
        raise DataError(path, "truncated LAZ: no point data after the header")
    return count


def _probe_e57(path: Path) -> int:
    import pye57

    try:
        e57 = pye57.E57(str(path))
    except Exception as exc:  # libE57 raises its own untyped exceptions
        raise DataError(path, f"unreadable E57: {exc}") from exc
    try:
        return sum(int(e57.get_header(i).point_count) for i in range(e57.scan_count))
    except Exception as exc:
        raise DataError(path, f"unreadable E57 header: {exc}") from exc
    finally:
        e57.close()
