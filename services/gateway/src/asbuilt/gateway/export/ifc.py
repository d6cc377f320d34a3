"""IFC4 export of segments.json: project/site/building/storey and one element per detected instance.

Input `segments` is the dict of segments.json:
    {"labels": [str, ...],
     "instances": [{"id": int | str, "label": int (index into labels) | str, "confidence": float 0..1,
                    "status": "verified" | "flagged", "points": int (point count), "views": [view refs],
                    "aabb": {"min": [x, y, z], "max": [x, y, z]} | [[x, y, z], [x, y, z]]  (metres),
                    optional "mesh": {"vertices": [[x, y, z], ...] metres, "faces": [[i, j, k], ...]}}]}
    optional "job_id" (str), used to make element GlobalIds unique per job.
Geometry is the instance's mesh when given, else its axis-aligned box.
"""

from __future__ import annotations

import os
import tempfile
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.core.errors import DataError

IFC_CLASSES: dict[str, tuple[str, str]] = {
    "wall": ("IfcWall", "SOLIDWALL"),
    "floor": ("IfcSlab", "FLOOR"),
    "ceiling": ("IfcCovering", "CEILING"),
    "door": ("IfcDoor", "DOOR"),
    "window": ("IfcWindow", "WINDOW"),
    "vent": ("IfcAirTerminal", "GRILLE"),
    "light": ("IfcLightFixture", "NOTDEFINED"),
    "urinal": ("IfcSanitaryTerminal", "URINAL"),
    "basin": ("IfcSanitaryTerminal", "WASHHANDBASIN"),
    "partition": ("IfcPlate", "USERDEFINED"),
    "pipe": ("IfcPipeSegment", "RIGIDSEGMENT"),
    "valve": ("IfcValve", "NOTDEFINED"),
    "sprinkler": ("IfcFireSuppressionTerminal", "SPRINKLER"),
}
"""Label -> (IFC4 class, PredefinedType); any other label becomes IfcBuildingElementProxy USERDEFINED."""

GUID_NAMESPACE = uuid.UUID("5b7f0c2e-4a1d-4f0e-9a57-3f1b2c9d8e61")
PSET_NAME = "Asbuilt_Detection"


def element_guid(instance_id: Any, scope: str = "") -> str:
    """The IFC GlobalId (22 chars) of an instance's element; stable, so BCF topics can point at it."""
    import ifcopenshell.guid

    return ifcopenshell.guid.compress(uuid.uuid5(GUID_NAMESPACE, f"{scope}/{instance_id}").hex)


def label_name(segments: dict, instance: dict) -> str:
    """The instance's label as a string (segments.json stores an index into `labels`, or a name)."""
    label = instance.get("label")
    labels = segments.get("labels") or []
    if isinstance(label, bool):
        raise DataError("segments.json", f"instance {instance.get('id')}: label must be an index or a name")
    if isinstance(label, int):
        if not 0 <= label < len(labels):
            raise DataError("segments.json", f"instance {instance.get('id')}: label index {label} outside labels")
        return str(labels[label])
    if isinstance(label, str) and label:
        return label
    raise DataError("segments.json", f"instance {instance.get('id')}: missing label")


def aabb_of(instance: dict) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) corners (3,) float64 metres of an instance's aabb; DataError if missing or not finite."""
    box = instance.get("aabb")
    if isinstance(box, dict):
        lo, hi = box.get("min"), box.get("max")
    elif isinstance(box, (list, tuple)) and len(box) == 2:
        lo, hi = box
    else:
        raise DataError("segments.json", f"instance {instance.get('id')}: aabb must be {{'min': [x,y,z], 'max': [x,y,z]}}")
    try:
        lo_a, hi_a = np.asarray(lo, dtype=np.float64).reshape(3), np.asarray(hi, dtype=np.float64).reshape(3)
    except (TypeError, ValueError) as exc:
        raise DataError("segments.json", f"instance {instance.get('id')}: aabb corners must be 3 numbers") from exc
    if not (np.isfinite(lo_a).all() and np.isfinite(hi_a).all()) or (hi_a < lo_a).any():
        raise DataError("segments.json", f"instance {instance.get('id')}: aabb must be finite with min <= max")
    return lo_a, hi_a


def _box_mesh(size: np.ndarray) -> tuple[list[list[float]], list[list[int]]]:
    size = np.maximum(size, 1e-3)
    sx, sy, sz = (float(v) for v in size)
    verts = [[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0], [0, 0, sz], [sx, 0, sz], [sx, sy, sz], [0, sy, sz]]
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    return verts, faces


def _views_text(views: Any) -> str:
    if not isinstance(views, list):
        return ""
    out = []
    for v in views:
        if isinstance(v, dict):
            v = v.get("id", v.get("index", v.get("view", "")))
        out.append(str(v))
    return ",".join(out)


def write_ifc(segments: dict, out_path: str | os.PathLike, *, project_name: str = "asbuilt") -> int:
    """Write an IFC4 file for `segments` (see the module doc); returns the number of elements. Atomic."""
    import ifcopenshell
    import ifcopenshell.api.aggregate
    import ifcopenshell.api.context
    import ifcopenshell.api.geometry
    import ifcopenshell.api.pset
    import ifcopenshell.api.root
    import ifcopenshell.api.spatial
    import ifcopenshell.api.unit

    instances = segments.get("instances")
    if not isinstance(instances, list):
        raise DataError("segments.json", "'instances' must be a list")
    scope = str(segments.get("job_id", ""))
    f = ifcopenshell.file(schema="IFC4")
    project = ifcopenshell.api.root.create_entity(f, ifc_class="IfcProject", name=project_name)
    ifcopenshell.api.unit.assign_unit(f)
    model = ifcopenshell.api.context.add_context(f, context_type="Model")
    body = ifcopenshell.api.context.add_context(
        f, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW", parent=model
    )
    site = ifcopenshell.api.root.create_entity(f, ifc_class="IfcSite", name="Site")
    building = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuilding", name="Building")
    storey = ifcopenshell.api.root.create_entity(f, ifc_class="IfcBuildingStorey", name="Captured storey")
    ifcopenshell.api.aggregate.assign_object(f, products=[site], relating_object=project)
    ifcopenshell.api.aggregate.assign_object(f, products=[building], relating_object=site)
    ifcopenshell.api.aggregate.assign_object(f, products=[storey], relating_object=building)
    for obj in (site, building, storey):
        ifcopenshell.api.geometry.edit_object_placement(f, product=obj)

    elements = []
    for inst in instances:
        if not isinstance(inst, dict) or "id" not in inst:
            raise DataError("segments.json", "every instance needs an 'id'")
        name = label_name(segments, inst)
        ifc_class, predefined = IFC_CLASSES.get(name.lower(), ("IfcBuildingElementProxy", "USERDEFINED"))
        el = ifcopenshell.api.root.create_entity(f, ifc_class=ifc_class, predefined_type=predefined, name=f"{name} {inst['id']}")
        el.GlobalId = element_guid(inst["id"], scope)
        if predefined == "USERDEFINED" or hasattr(el, "ObjectType"):
            el.ObjectType = name
        lo, hi = aabb_of(inst)
        mesh = inst.get("mesh")
        matrix = np.eye(4)
        if isinstance(mesh, dict) and mesh.get("vertices") and mesh.get("faces"):
            verts = np.asarray(mesh["vertices"], dtype=np.float64).reshape(-1, 3)
            faces = [list(map(int, face)) for face in mesh["faces"]]
            if not np.isfinite(verts).all() or any(i < 0 or i >= len(verts) for face in faces for i in face):
                raise DataError("segments.json", f"instance {inst['id']}: mesh has non-finite vertices or bad face indices")
            matrix[:3, 3] = lo
            vert_list, face_list = (verts - lo).tolist(), faces
        else:
            matrix[:3, 3] = lo
            vert_list, face_list = _box_mesh(hi - lo)
        ifcopenshell.api.geometry.edit_object_placement(f, product=el, matrix=matrix)
        rep = ifcopenshell.api.geometry.add_mesh_representation(f, context=body, vertices=[vert_list], faces=[face_list])
        ifcopenshell.api.geometry.assign_representation(f, product=el, representation=rep)
        pset = ifcopenshell.api.pset.add_pset(f, product=el, name=PSET_NAME)
        ifcopenshell.api.pset.edit_pset(
            f,
            pset=pset,
            properties={
                "InstanceId": str(inst["id"]),
                "Label": name,
                "Confidence": float(inst.get("confidence", 0.0)),
                "Status": str(inst.get("status", "")),
                "Views": _views_text(inst.get("views")),
                "PointCount": int(inst.get("points", 0) if not isinstance(inst.get("points"), list) else len(inst["points"])),
            },
        )
        elements.append(el)
    if elements:
        ifcopenshell.api.spatial.assign_container(f, products=elements, relating_structure=storey)
    out_path = Path(out_path)
    fd, tmp = tempfile.mkstemp(dir=out_path.parent, prefix=f".{out_path.name}.", suffix=".ifc")
    os.close(fd)
    try:
        f.write(tmp)
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return len(elements)
