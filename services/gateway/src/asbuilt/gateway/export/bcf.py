"""BCF 3.0 export: one topic per flagged instance with a perspective viewpoint, snapshot and hypothesis.

Input `flagged` is a list of dicts, one per instance that needs review:
    {"id": int | str,                 instance id from segments.json
     "label": str,                    label name
     "hypothesis": str,               why it is flagged (becomes the topic description)
     "confidence": float,             0..1 (optional)
     "camera": {"K": 3x3 px, "world_to_camera": 4x4 (OpenCV axes: x right, y down, z forward),
                "width": px, "height": px} | None,
     "aabb": {"min": [x,y,z], "max": [x,y,z]} (metres; used for a viewpoint when camera is None),
     "snapshot": path of a PNG | None,
     "ifc_guid": GlobalId of the element in model.ifc (optional)}
"""

from __future__ import annotations

import math
import os
import tempfile
import time
import uuid
import zipfile
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from asbuilt.core.errors import DataError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def camera_to_bcf(K: Any, world_to_camera: Any, width: int, height: int) -> dict:
    """A pinhole camera as a BCF perspective camera.

    K (3, 3) pixels, world_to_camera (4, 4) OpenCV axes, image width/height in pixels ->
    {"position" (3,) metres, "direction" (3,) unit, "up" (3,) unit, "fov_deg": vertical field of view in
    degrees, "aspect": width / height of the view frustum}."""
    K = np.asarray(K, dtype=np.float64).reshape(3, 3)
    T = np.asarray(world_to_camera, dtype=np.float64).reshape(4, 4)
    if not (np.isfinite(K).all() and np.isfinite(T).all()) or K[0, 0] <= 0 or K[1, 1] <= 0 or width <= 0 or height <= 0:
        raise DataError("camera", "K, world_to_camera must be finite with positive focal lengths and image size")
    R, t = T[:3, :3], T[:3, 3]
    position = -R.T @ t
    direction = R.T @ np.array([0.0, 0.0, 1.0])
    up = R.T @ np.array([0.0, -1.0, 0.0])
    fov = 2.0 * math.degrees(math.atan(height / (2.0 * K[1, 1])))
    aspect = (width / K[0, 0]) / (height / K[1, 1])
    return {
        "position": position.tolist(),
        "direction": (direction / np.linalg.norm(direction)).tolist(),
        "up": (up / np.linalg.norm(up)).tolist(),
        "fov_deg": fov,
        "aspect": aspect,
    }


def camera_from_aabb(aabb: dict, fov_deg: float = 60.0, aspect: float = 4 / 3) -> dict:
    """A BCF camera looking down at the box centre from above one corner, the whole box in view (z up)."""
    lo = np.asarray(aabb["min"], dtype=np.float64)
    hi = np.asarray(aabb["max"], dtype=np.float64)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.25)
    distance = radius / math.tan(math.radians(fov_deg) / 2) * 1.2
    offset = np.array([1.0, 1.0, 1.0]) / math.sqrt(3)
    position = centre + offset * distance
    direction = -offset
    up = np.array([0.0, 0.0, 1.0]) - direction * direction[2]
    return {"position": position.tolist(), "direction": direction.tolist(), "up": (up / np.linalg.norm(up)).tolist(),
            "fov_deg": fov_deg, "aspect": aspect}


def _xyz(parent: ET.Element, tag: str, v: list[float]) -> None:
    node = ET.SubElement(parent, tag)
    for axis, value in zip("XYZ", v):
        ET.SubElement(node, axis).text = f"{float(value):.6f}"


def _xml(root: ET.Element) -> bytes:
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _viewpoint(guid: str, cam: dict, ifc_guid: str | None) -> bytes:
    vi = ET.Element("VisualizationInfo", {"Guid": guid})
    if ifc_guid:
        comps = ET.SubElement(vi, "Components")
        sel = ET.SubElement(comps, "Selection")
        ET.SubElement(sel, "Component", {"IfcGuid": ifc_guid})
        ET.SubElement(comps, "Visibility", {"DefaultVisibility": "true"})
    pc = ET.SubElement(vi, "PerspectiveCamera")
    _xyz(pc, "CameraViewPoint", cam["position"])
    _xyz(pc, "CameraDirection", cam["direction"])
    _xyz(pc, "CameraUpVector", cam["up"])
    ET.SubElement(pc, "FieldOfView").text = f"{cam['fov_deg']:.4f}"
    ET.SubElement(pc, "AspectRatio").text = f"{cam['aspect']:.6f}"
    return _xml(vi)


def _markup(topic_guid: str, vp_guid: str, item: dict, has_snapshot: bool, created: str) -> bytes:
    root = ET.Element("Markup")
    topic = ET.SubElement(root, "Topic", {"Guid": topic_guid, "TopicType": "Issue", "TopicStatus": "Open"})
    ET.SubElement(topic, "Title").text = f"Review {item.get('label', 'element')} {item['id']}"
    labels = ET.SubElement(topic, "Labels")
    ET.SubElement(labels, "Label").text = str(item.get("label", "unlabelled"))
    ET.SubElement(topic, "CreationDate").text = created
    ET.SubElement(topic, "CreationAuthor").text = "asbuilt"
    description = str(item.get("hypothesis") or "flagged for review")
    if item.get("confidence") is not None:
        description += f" (confidence {float(item['confidence']):.2f})"
    ET.SubElement(topic, "Description").text = description
    vps = ET.SubElement(topic, "Viewpoints")
    vp = ET.SubElement(vps, "ViewPoint", {"Guid": vp_guid})
    ET.SubElement(vp, "Viewpoint").text = "viewpoint.bcfv"
    if has_snapshot:
        ET.SubElement(vp, "Snapshot").text = "snapshot.png"
    return _xml(root)


def write_bcf(flagged: list[dict], out_path: str | os.PathLike, *, project_name: str = "asbuilt", scope: str = "") -> int:
    """Write a BCF 3.0 zip with one topic per item of `flagged` (see the module doc); returns the topic count."""
    created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    out_path = Path(out_path)
    fd, tmp = tempfile.mkstemp(dir=out_path.parent, prefix=f".{out_path.name}.", suffix=".zip")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            version = ET.Element("Version", {"VersionId": "3.0"})
            z.writestr("bcf.version", _xml(version))
            pinfo = ET.Element("ProjectInfo")
            proj = ET.SubElement(pinfo, "Project", {"ProjectId": str(uuid.uuid5(uuid.NAMESPACE_URL, f"asbuilt/{scope}"))})
            ET.SubElement(proj, "Name").text = project_name
            z.writestr("project.bcfp", _xml(pinfo))
            ext = ET.Element("Extensions")
            ET.SubElement(ET.SubElement(ext, "TopicTypes"), "TopicType").text = "Issue"
            ET.SubElement(ET.SubElement(ext, "TopicStatuses"), "TopicStatus").text = "Open"
            z.writestr("extensions.xml", _xml(ext))
            for item in flagged:
                if "id" not in item:
                    raise DataError("flagged", "every flagged item needs an 'id'")
                topic_guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"asbuilt/{scope}/topic/{item['id']}"))
                vp_guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"asbuilt/{scope}/viewpoint/{item['id']}"))
                cam_in = item.get("camera")
                if cam_in:
                    cam = camera_to_bcf(cam_in["K"], cam_in["world_to_camera"], int(cam_in["width"]), int(cam_in["height"]))
                elif item.get("aabb"):
                    cam = camera_from_aabb(item["aabb"])
                else:
                    raise DataError("flagged", f"item {item['id']} has neither a camera nor an aabb for its viewpoint")
                snapshot = item.get("snapshot")
                png = b""
                if snapshot and Path(snapshot).is_file():
                    png = Path(snapshot).read_bytes()
                    if not png.startswith(PNG_MAGIC):
                        png = b""
                z.writestr(f"{topic_guid}/markup.bcf", _markup(topic_guid, vp_guid, item, bool(png), created))
                z.writestr(f"{topic_guid}/viewpoint.bcfv", _viewpoint(vp_guid, cam, item.get("ifc_guid")))
                if png:
                    z.writestr(f"{topic_guid}/snapshot.png", png)
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return len(flagged)
