"""Tests of the labelled.ply and LAS/LAZ writers: every point in input order, labels and codes kept."""

from __future__ import annotations

import json

import laspy
import numpy as np
import plyfile
import pytest

from asbuilt.core.errors import InputError
from asbuilt.core.scene import PointCloud, las_class_codes, read_labelled_ply, write_labelled_ply, write_las

LABELS = ["wall", "pipe", "ground", "valve"]


def _cloud(with_rgb: bool = True) -> PointCloud:
    rng = np.random.default_rng(3)
    xyz = rng.uniform(0, 30, size=(1000, 3)) + [2_500_000.0, 1_200_000.0, 400.0]  # large site coordinates
    xyz[[5, 600]] = np.nan
    rgb = rng.integers(0, 256, size=(1000, 3), dtype=np.uint8) if with_rgb else None
    return PointCloud(xyz=xyz, rgb=rgb, intensity=rng.uniform(0, 1, 1000).astype(np.float32))


def _labels(n: int):
    rng = np.random.default_rng(4)
    return rng.integers(-1, 50, n).astype(np.int32), rng.integers(-1, len(LABELS), n).astype(np.int32)


@pytest.mark.parametrize("with_rgb", [True, False])
def test_labelled_ply_keeps_every_point_in_order(tmp_path, with_rgb):
    cloud = _cloud(with_rgb)
    instance, label = _labels(len(cloud))
    path = tmp_path / "labelled.ply"
    write_labelled_ply(path, cloud, instance, label, LABELS)
    raw = plyfile.PlyData.read(str(path))
    v = raw["vertex"]
    assert len(v) == 1000
    assert v["x"].dtype == np.float64 and v["instance"].dtype == np.int32 and v["label"].dtype == np.int32
    np.testing.assert_array_equal(np.stack([v["x"], v["y"], v["z"]], 1), cloud.xyz)  # bit-exact, NaN included
    np.testing.assert_array_equal(v["instance"], instance)
    np.testing.assert_array_equal(v["label"], label)
    assert ("red" in v.data.dtype.names) == with_rgb
    if with_rgb:
        np.testing.assert_array_equal(np.stack([v["red"], v["green"], v["blue"]], 1), cloud.rgb)
    comment = next(c for c in raw.comments if c.startswith("asbuilt_labels "))
    assert json.loads(comment.split(" ", 1)[1]) == LABELS
    xyz, inst2, lab2, names = read_labelled_ply(path)
    assert names == LABELS and (inst2 == instance).all() and (lab2 == label).all()


def test_labelled_ply_rejects_bad_labels_and_leaves_nothing(tmp_path):
    cloud = _cloud()
    instance, label = _labels(len(cloud))
    path = tmp_path / "labelled.ply"
    with pytest.raises(InputError, match="label values"):
        write_labelled_ply(path, cloud, instance, np.full(1000, 4, np.int32), LABELS)
    with pytest.raises(InputError, match="shape"):
        write_labelled_ply(path, cloud, instance[:10], label, LABELS)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, with_rgb", [("labelled.laz", True), ("labelled.las", False)])
def test_las_classification_codes_vlr_and_withheld_invalid_points(tmp_path, name, with_rgb):
    cloud = _cloud(with_rgb)
    instance, label = _labels(len(cloud))
    path = tmp_path / name
    codes = write_las(path, cloud, label, LABELS, instance=instance)
    assert codes == {"wall": 64, "pipe": 65, "ground": 2, "valve": 66}
    las = laspy.read(str(path))
    assert len(las.points) == 1000
    expect = np.where(label < 0, 1, np.array([64, 65, 2, 66])[label])
    np.testing.assert_array_equal(las.classification, expect)
    np.testing.assert_array_equal(las.instance, instance)
    ok = cloud.valid
    np.testing.assert_allclose(las.xyz[ok], cloud.xyz[ok], atol=1e-4)
    np.testing.assert_array_equal(np.asarray(las.withheld).astype(bool), ~ok)
    assert las.header.point_format.id == (7 if with_rgb else 6)
    if with_rgb:
        np.testing.assert_array_equal(np.asarray(las.red) >> 8, cloud.rgb[:, 0])
    assert [p.name for p in tmp_path.iterdir()] == [name]
    vlr = next(v for v in las.vlrs if v.user_id == "asbuilt")
    assert json.loads(vlr.record_data)["codes"] == codes


def test_las_code_table_limits():
    assert las_class_codes(["Building", "tree"]) == {"Building": 6, "tree": 5}
    with pytest.raises(InputError, match="too many labels"):
        las_class_codes([f"thing{i}" for i in range(193)])
