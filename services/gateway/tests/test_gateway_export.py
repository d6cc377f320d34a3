"""IFC and BCF exporters on constructed segments.json dicts, read back with ifcopenshell and zip + XML."""

from __future__ import annotations

import math
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from asbuilt.core.errors import DataError
from asbuilt.gateway.export.bcf import camera_to_bcf, write_bcf
from asbuilt.gateway.export.ifc import IFC_CLASSES, element_guid, write_ifc
from asbuilt.gateway.export.results import camera_of, export_job

LABELS = ["door", "window", "vent", "light", "urinal", "partition", "basin", "wall", "floor", "ceiling", "pipe",
          "valve", "sprinkler", "scaffold"]


def _segments() -> dict:
    rng = np.random.default_rng(3)
    instances = []
    for i, _ in enumerate(LABELS):
        lo = rng.uniform(-5, 5, 3)
        instances.append({"id": 100 + i, "label": i, "confidence": float(rng.uniform(0.5, 1)),
                          "status": "flagged" if i % 5 == 0 else "verified", "points": int(rng.integers(5, 500)),
                          "aabb": {"min": lo.tolist(), "max": (lo + rng.uniform(0.1, 2, 3)).tolist()}, "views": [0, i]})
    return {"labels": LABELS, "instances": instances, "job_id": "job-test"}


def test_ifc_has_one_typed_element_per_instance_with_geometry_and_pset(tmp_path) -> None:
    import ifcopenshell
    import ifcopenshell.geom
    import ifcopenshell.util.element as ue

    seg = _segments()
    assert write_ifc(seg, tmp_path / "m.ifc") == len(seg["instances"])
    f = ifcopenshell.open(str(tmp_path / "m.ifc"))
    assert f.schema == "IFC4"
    assert [len(f.by_type(t)) for t in ("IfcProject", "IfcSite", "IfcBuilding", "IfcBuildingStorey")] == [1, 1, 1, 1]
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    for inst in seg["instances"]:
        el = f.by_guid(element_guid(inst["id"], "job-test"))
        name = LABELS[inst["label"]]
        cls, predefined = IFC_CLASSES.get(name, ("IfcBuildingElementProxy", "USERDEFINED"))
        assert el.is_a() == cls and el.PredefinedType == predefined
        assert ue.get_container(el).is_a("IfcBuildingStorey")
        pset = ue.get_psets(el)["Asbuilt_Detection"]
        assert pset["Confidence"] == pytest.approx(inst["confidence"])
        assert pset["Status"] == inst["status"] and pset["Views"] == f"0,{inst['label']}"
        verts = np.asarray(ifcopenshell.geom.create_shape(settings, el).geometry.verts).reshape(-1, 3)
        np.testing.assert_allclose(verts.min(0), inst["aabb"]["min"], atol=1e-4)
        np.testing.assert_allclose(verts.max(0), inst["aabb"]["max"], atol=1e-4)
    assert f.by_guid(element_guid(113, "job-test")).ObjectType == "scaffold"


def test_ifc_rejects_bad_segments(tmp_path) -> None:
    with pytest.raises(DataError, match="label index"):
        write_ifc({"labels": ["wall"], "instances": [{"id": 1, "label": 4, "aabb": {"min": [0, 0, 0], "max": [1, 1, 1]}}]},
                  tmp_path / "m.ifc")
    with pytest.raises(DataError, match="aabb"):
        write_ifc({"labels": ["wall"], "instances": [{"id": 1, "label": 0, "aabb": {"min": [0, 0, 0], "max": [1, float("nan"), 1]}}]},
                  tmp_path / "m.ifc")
    assert not list(tmp_path.iterdir())


def test_camera_to_bcf_matches_the_pinhole() -> None:
    yaw = math.radians(30)
    # camera at (2, -3, 1.5) looking along world (sin yaw, cos yaw, 0), world z up
    fwd = np.array([math.sin(yaw), math.cos(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    right = np.cross(down, fwd)
    R = np.stack([right, down, fwd])
    C = np.array([2.0, -3.0, 1.5])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ C
    K = [[400.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]
    cam = camera_to_bcf(K, T, 640, 480)
    np.testing.assert_allclose(cam["position"], C, atol=1e-9)
    np.testing.assert_allclose(cam["direction"], fwd, atol=1e-9)
    np.testing.assert_allclose(cam["up"], [0, 0, 1], atol=1e-9)
    assert cam["fov_deg"] == pytest.approx(2 * math.degrees(math.atan(240 / 500)))
    assert cam["aspect"] == pytest.approx((640 / 400) / (480 / 500))
    with pytest.raises(DataError):
        camera_to_bcf([[0, 0, 0], [0, 0, 0], [0, 0, 1]], T, 640, 480)


def test_bcf_topics_viewpoints_snapshots(tmp_path) -> None:
    png = tmp_path / "snap.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 16)
    cam = {"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "world_to_camera": np.eye(4).tolist(), "width": 640, "height": 480}
    flagged = [
        {"id": 1, "label": "pipe", "hypothesis": "missing terminal device", "confidence": 0.4, "camera": cam,
         "snapshot": str(png), "ifc_guid": element_guid(1)},
        {"id": 2, "label": "valve", "hypothesis": "ambiguous label", "camera": None,
         "aabb": {"min": [0, 0, 0], "max": [1, 1, 1]}},
    ]
    assert write_bcf(flagged, tmp_path / "r.bcf") == 2
    z = zipfile.ZipFile(tmp_path / "r.bcf")
    assert ET.fromstring(z.read("bcf.version")).get("VersionId") == "3.0"
    topics = {}
    for name in z.namelist():
        if name.endswith("/markup.bcf"):
            topic = ET.fromstring(z.read(name)).find("Topic")
            topics[topic.findtext("Labels/Label")] = (name.split("/")[0], topic)
    assert set(topics) == {"pipe", "valve"}
    folder, topic = topics["pipe"]
    assert topic.get("Guid") == folder
    assert topic.findtext("Description").startswith("missing terminal device")
    assert topic.find("Viewpoints/ViewPoint/Snapshot").text == "snapshot.png"
    assert z.read(f"{folder}/snapshot.png") == png.read_bytes()
    vp = ET.fromstring(z.read(f"{folder}/viewpoint.bcfv"))
    d = [float(vp.findtext(f"PerspectiveCamera/CameraDirection/{a}")) for a in "XYZ"]
    u = [float(vp.findtext(f"PerspectiveCamera/CameraUpVector/{a}")) for a in "XYZ"]
    assert d == pytest.approx([0, 0, 1]) and u == pytest.approx([0, -1, 0])
    assert vp.find("Components/Selection/Component").get("IfcGuid") == element_guid(1)
    folder2, topic2 = topics["valve"]
    assert topic2.find("Viewpoints/ViewPoint/Snapshot") is None
    assert f"{folder2}/snapshot.png" not in z.namelist()
    vp2 = ET.fromstring(z.read(f"{folder2}/viewpoint.bcfv"))
    pos = np.array([float(vp2.findtext(f"PerspectiveCamera/CameraViewPoint/{a}")) for a in "XYZ"])
    d2 = np.array([float(vp2.findtext(f"PerspectiveCamera/CameraDirection/{a}")) for a in "XYZ"])
    to_centre = np.array([0.5, 0.5, 0.5]) - pos
    assert np.dot(to_centre / np.linalg.norm(to_centre), d2) == pytest.approx(1.0)


def test_camera_lookup_from_trace_views_and_export_job(tmp_path) -> None:
    import json

    cam = {"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "world_to_camera": np.eye(4).tolist(), "width": 640, "height": 480}
    trace = {"views": [{"id": 7, "camera": cam}]}
    assert camera_of({"views": [3, 7]}, trace) == cam
    assert camera_of({"views": [{"camera": cam}]}, {}) == cam
    assert camera_of({"views": [3]}, trace) is None
    seg = _segments()
    (tmp_path / "segments.json").write_text(json.dumps(seg))
    (tmp_path / "trace.json").write_text(json.dumps(trace))
    counts = export_job(tmp_path, "job-x")
    assert counts == {"elements": len(seg["instances"]), "topics": sum(i["status"] == "flagged" for i in seg["instances"])}
    with pytest.raises(DataError, match="segments.json"):
        export_job(tmp_path / "missing", "job-y")
