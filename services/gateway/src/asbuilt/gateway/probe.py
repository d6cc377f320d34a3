"""Header checks of uploaded scan parts: the format from the first bytes, then the scene probes (DataError)."""

from __future__ import annotations

import json
from pathlib import Path

from asbuilt.core.errors import DataError

CLOUD_FORMATS = {"ply": ".ply", "pcd": ".pcd", "las": ".las", "laz": ".laz", "e57": ".e57"}


def sniff(head: bytes, filename: str) -> str | None:
    """The file format from its first bytes ('ply', 'pcd', 'las', 'laz', 'e57', 'json') or None."""
    if head.startswith(b"ply\n") or head.startswith(b"ply\r\n"):
        return "ply"
    if head.startswith(b"ASTM-E57"):
        return "e57"
    if head.startswith(b"LASF"):
        return "laz" if filename.lower().endswith(".laz") else "las"
    text = head.lstrip()
    if text.startswith(b"# .PCD") or text.startswith(b"VERSION") or text.startswith(b"FIELDS"):
        return "pcd"
    if text.startswith(b"{"):
        return "json"
    return None


def probe_splat(path: Path) -> dict:
    """Header facts of a 3DGS PLY splat (asbuilt.core.scene.probe_splat). Raises DataError."""
    from asbuilt.core.scene import probe_splat as _probe

    return _describe(_probe(path))


def probe_cloud(path: Path) -> dict:
    """Header facts of a point cloud (PLY, PCD, LAS/LAZ, E57 by suffix; asbuilt.core.scene.probe_cloud). Raises DataError."""
    from asbuilt.core.scene import probe_cloud as _probe

    return _describe(_probe(path))


def check_anchors(path: Path) -> dict:
    """Check anchors.json = {"pairs": [{"splat": [x,y,z], "cloud": [x,y,z]}, ...]}; raises DataError."""
    from asbuilt.core.messages import AnchorPair

    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(path, f"not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("pairs"), list):
        raise DataError(path, 'expected {"pairs": [{"splat": [x, y, z], "cloud": [x, y, z]}, ...]}')
    for i, pair in enumerate(doc["pairs"]):
        try:
            AnchorPair.model_validate(pair)
        except Exception as exc:
            raise DataError(path, f"pair {i} is not {{'splat': [x, y, z], 'cloud': [x, y, z]}}") from exc
    return {"pairs": len(doc["pairs"])}


def _describe(info: object) -> dict:
    if isinstance(info, dict):
        return {k: v for k, v in info.items() if isinstance(v, (str, int, float, bool, list, type(None)))}
    fields = getattr(info, "__dataclass_fields__", None) or getattr(info, "model_fields", None) or {}
    out = {}
    for name in fields:
        value = getattr(info, name, None)
        if isinstance(value, (str, int, float, bool, type(None))):
            out[name] = value
        elif isinstance(value, (tuple, list)) and all(isinstance(x, (str, int, float)) for x in value):
            out[name] = list(value)
    return out
