"""Synthetic site files: PLY layouts readable by plyfile and the project readers, gt.json / anchors.json
round trips, id run-length coding, and the `asbuilt synth` command in its own process."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plyfile import PlyData

from asbuilt.core.errors import DataError
from asbuilt.core.scene import read_cloud, read_splat
from asbuilt.synth import decode_ids, encode_ids, generate_site, read_gt, write_site

SPLAT_PROPS = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
               "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    site = generate_site(21)
    out = tmp_path_factory.mktemp("site21")
    return site, write_site(site, out)


def test_splat_ply_has_inria_layout(written):
    site, paths = written
    ply = PlyData.read(str(paths["splat.ply"]))
    v = ply["vertex"]
    names = [p.name for p in v.properties]
    assert names == SPLAT_PROPS
    assert all(p.val_dtype in ("f4", "float32", "float") for p in v.properties)
    assert v.count == len(site.splat)
    back = read_splat(paths["splat.ply"])
    np.testing.assert_allclose(back.means, site.splat.means, atol=1e-6)
    np.testing.assert_allclose(back.scales, site.splat.scales, rtol=1e-5)
    np.testing.assert_allclose(back.opacities, site.splat.opacities, atol=1e-5)
    np.testing.assert_allclose(back.colours, site.splat.colours, atol=1e-5)


def test_cloud_ply_has_double_xyz_and_uchar_colour(written):
    site, paths = written
    v = PlyData.read(str(paths["cloud.ply"]))["vertex"]
    assert [(p.name, np.dtype(p.val_dtype).str[1:]) for p in v.properties] == [
        ("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    xyz = np.stack([v["x"], v["y"], v["z"]], 1)
    np.testing.assert_array_equal(xyz, site.cloud_xyz)
    cloud = read_cloud(paths["cloud.ply"])
    assert len(cloud.xyz) == len(site.cloud_xyz)
    np.testing.assert_array_equal(cloud.rgb, site.cloud_rgb)


def test_gt_and_anchors_round_trip(written):
    site, paths = written
    gt = read_gt(paths["gt.json"])
    np.testing.assert_array_equal(gt["cloud_instance"], site.cloud_instance)
    np.testing.assert_array_equal(gt["splat_instance"], site.splat_instance)
    assert len(gt["cloud_instance"]) == PlyData.read(str(paths["cloud.ply"]))["vertex"].count
    assert gt["instances"] == site.gt["instances"]
    assert gt["topology"] == site.gt["topology"]
    anchors = json.loads(paths["anchors.json"].read_text())
    assert anchors == site.anchors and len(anchors["pairs"]) >= 4
    assert paths["gt.json"].stat().st_size < 2_000_000
    assert not list(paths["gt.json"].parent.glob(".*tmp*")), "no temporary files left behind"


def test_read_gt_rejects_other_documents(tmp_path):
    p = tmp_path / "gt.json"
    p.write_text(json.dumps({"instances": []}))
    with pytest.raises(DataError, match="format"):
        read_gt(p)
    p.write_text("{not json")
    with pytest.raises(DataError, match="JSON"):
        read_gt(p)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(min_value=-1, max_value=40), max_size=300))
def test_rle_round_trip(ids):
    arr = np.asarray(ids, dtype=np.int32)
    enc = encode_ids(arr)
    assert sum(enc["counts"]) == len(arr)
    np.testing.assert_array_equal(decode_ids(json.loads(json.dumps(enc))), arr)


def test_decode_ids_rejects_inconsistent_runs():
    with pytest.raises(DataError, match="same length"):
        decode_ids({"encoding": "rle", "values": [1, 2], "counts": [3]})
    with pytest.raises(DataError, match="length"):
        decode_ids({"encoding": "rle", "length": 5, "values": [1], "counts": [3]})
    with pytest.raises(DataError, match="encoding"):
        decode_ids({"encoding": "zip"})


def test_cli_writes_the_four_files(tmp_path):
    out = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "asbuilt.cli.main", "synth", "--seed", "4", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for name in ("splat.ply", "cloud.ply", "anchors.json", "gt.json"):
        assert (out / name).stat().st_size > 0
    gt = read_gt(out / "gt.json")
    assert gt["seed"] == 4 and gt["size"] == "small"
    assert "sprinkler" in proc.stdout


def test_cli_rejects_bad_arguments(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "asbuilt.cli.main", "synth", "--seed", "-2", "--out",
                           str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "seed" in proc.stderr
    assert not (tmp_path / "x").exists()
    proc = subprocess.run([sys.executable, "-m", "asbuilt.cli.main", "synth", "--seed", "1", "--size", "huge",
                           "--out", str(tmp_path / "y")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "huge" in proc.stderr
