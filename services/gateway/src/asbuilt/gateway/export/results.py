"""Turn a finished segment job's folder into model.ifc and review.bcf (reads segments.json and trace.json).

Cameras of flagged instances are looked up, in order, in: the instance's "camera"; the instance's "views"
entries (a dict holding a camera, or an id/index into trace.json "views"); the last view is preferred.
Snapshots: the instance's "snapshot" (a path relative to the job folder), else snapshots/<id>.png.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from asbuilt.core.errors import DataError

from .bcf import write_bcf
from .ifc import element_guid, label_name, write_ifc


def _load(path: Path, required: bool) -> dict:
    if not path.is_file():
        if required:
            raise DataError(path.name, "the orchestrator did not write it")
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(path.name, f"not readable JSON ({exc})") from exc
    if not isinstance(doc, dict):
        raise DataError(path.name, "must be a JSON object")
    return doc


def _is_camera(obj: Any) -> bool:
    return isinstance(obj, dict) and {"K", "world_to_camera", "width", "height"} <= set(obj)


def _trace_views(trace: dict) -> dict[str, dict]:
    out: dict[str, dict] = {}
    views = trace.get("views")
    if isinstance(views, list):
        for i, view in enumerate(views):
            if not isinstance(view, dict):
                continue
            cam = view.get("camera") if _is_camera(view.get("camera")) else view if _is_camera(view) else None
            if cam is None:
                continue
            for key in ("id", "index", "view"):
                if key in view:
                    out[str(view[key])] = cam
            out.setdefault(str(i), cam)
    return out


def camera_of(instance: dict, trace: dict) -> dict | None:
    """The camera to review `instance` from (K, world_to_camera, width, height), or None."""
    if _is_camera(instance.get("camera")):
        return instance["camera"]
    views = _trace_views(trace)
    refs = instance.get("views") if isinstance(instance.get("views"), list) else []
    for ref in reversed(refs):
        if isinstance(ref, dict):
            if _is_camera(ref.get("camera")):
                return ref["camera"]
            if _is_camera(ref):
                return ref
            ref = ref.get("id", ref.get("index", ref.get("view")))
        if ref is not None and str(ref) in views:
            return views[str(ref)]
    return None


def flagged_items(segments: dict, trace: dict, job_dir: Path, scope: str) -> list[dict]:
    """The write_bcf input for every instance of segments.json with status "flagged"."""
    items = []
    for inst in segments.get("instances", []):
        if not isinstance(inst, dict) or inst.get("status") != "flagged":
            continue
        snap = inst.get("snapshot")
        snap_path = (job_dir / snap) if isinstance(snap, str) else job_dir / "snapshots" / f"{inst['id']}.png"
        try:
            snap_path.resolve().relative_to(job_dir.resolve())
        except ValueError:
            snap_path = None
        items.append({
            "id": inst["id"],
            "label": label_name(segments, inst),
            "hypothesis": inst.get("hypothesis") or inst.get("reason") or "",
            "confidence": inst.get("confidence"),
            "camera": camera_of(inst, trace),
            "aabb": inst.get("aabb") if isinstance(inst.get("aabb"), dict) else
            ({"min": inst["aabb"][0], "max": inst["aabb"][1]} if isinstance(inst.get("aabb"), list) else None),
            "snapshot": str(snap_path) if snap_path is not None and snap_path.is_file() else None,
            "ifc_guid": element_guid(inst["id"], scope),
        })
    return items


def export_job(job_dir: str | Path, scope: str) -> dict:
    """Write model.ifc and review.bcf into `job_dir`; returns {"elements": n, "topics": m}. Raises DataError."""
    job_dir = Path(job_dir)
    segments = _load(job_dir / "segments.json", required=True)
    trace = _load(job_dir / "trace.json", required=False)
    segments = {**segments, "job_id": scope}
    elements = write_ifc(segments, job_dir / "model.ifc")
    topics = write_bcf(flagged_items(segments, trace, job_dir, scope), job_dir / "review.bcf", scope=scope)
    return {"elements": elements, "topics": topics}
