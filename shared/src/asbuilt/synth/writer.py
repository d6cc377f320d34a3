"""`write_site`: a generated site as splat.ply, cloud.ply, anchors.json and gt.json in one folder, each written
atomically."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from asbuilt.core.scene import write_splat

from .site import Site


def _atomic(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_cloud_ply(path: str | os.PathLike, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY: x, y, z double (metres), red, green, blue uchar; points in array order."""
    data = np.empty(len(xyz), dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                                     ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    for i, k in enumerate("xyz"):
        data[k] = xyz[:, i]
    for i, k in enumerate(("red", "green", "blue")):
        data[k] = rgb[:, i]
    ply = PlyData([PlyElement.describe(data, "vertex")], text=False, byte_order="<",
                  comments=["asbuilt synthetic laser scan, site frame, metres"])
    _atomic(Path(path), lambda tmp: ply.write(tmp))


def _write_json(path: Path, doc: dict, indent: int | None) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(doc, f, indent=indent, separators=None if indent else (",", ":"))
            f.write("\n")
    _atomic(path, write)


def write_site(site: Site, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write the four files of `site` into out_dir (created if needed); returns name -> path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in ("splat.ply", "cloud.ply", "anchors.json", "gt.json")}
    write_splat(paths["splat.ply"], site.splat)
    write_cloud_ply(paths["cloud.ply"], site.cloud_xyz, site.cloud_rgb)
    _write_json(paths["anchors.json"], site.anchors, 2)
    _write_json(paths["gt.json"], site.gt, None)
    return paths
