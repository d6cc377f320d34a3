"""Tests of read_cloud (PLY, PCD, LAS/LAZ, E57) and the header probes on real captures and broken files."""

from __future__ import annotations

import laspy
import numpy as np
import open3d as o3d
import plyfile
import pye57
import pytest

from asbuilt.core.errors import DataError
from asbuilt.core.scene import probe_cloud, probe_splat, read_cloud
from asbuilt.core.scene.pcd import lzf_decompress
from asbuilt.core.testing import DATA_DIR

DATA = DATA_DIR
OFFICE = DATA / "pcl_kinect_frames" / "office1.pcd"
PUMP = DATA / "pye57_pumpA" / "pumpAVisualReferenceImage.e57"
FRUIT = DATA / "supersplat_fruit_drops_3dgs" / "fruit_drops_minimal.ply"


def _cloud(n: int = 500, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-5, 5, size=(n, 3)), rng.integers(0, 256, size=(n, 3), dtype=np.uint8)


def test_office_pcd_lzf_organised_with_nans_matches_open3d():
    cloud = read_cloud(OFFICE)
    assert len(cloud) == 640 * 480 and cloud.grid == (480, 640)
    assert cloud.dropped["non_finite"] == int((~cloud.valid).sum())
    assert 0.15 < (~cloud.valid).mean() < 0.2
    ref = o3d.io.read_point_cloud(str(OFFICE), remove_nan_points=False, remove_infinite_points=False)
    np.testing.assert_allclose(cloud.xyz, np.asarray(ref.points), equal_nan=True, atol=1e-6)
    ok = cloud.valid
    np.testing.assert_allclose(cloud.rgb[ok] / 255.0, np.asarray(ref.colors)[ok], atol=1 / 255 + 1e-6)
    z = cloud.xyz[ok, 2]
    assert 1.8 < z.min() and z.max() < 5.4


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_pcd_encodings_written_by_open3d(tmp_path, mode):
    xyz, rgb = _cloud(2000)
    xyz[::3] = np.round(xyz[::3], 1)  # repeated bytes so the LZF stream has back-references
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pc.colors = o3d.utility.Vector3dVector(rgb / 255.0)
    path = tmp_path / "c.pcd"
    o3d.io.write_point_cloud(str(path), pc, write_ascii=mode == "ascii", compressed=mode == "binary_compressed")
    assert f"DATA {mode}" in path.read_bytes()[:400].decode("ascii", "replace")
    cloud = read_cloud(path)
    np.testing.assert_allclose(cloud.xyz, xyz, atol=1e-5 if mode != "ascii" else 1e-4)
    np.testing.assert_array_equal(cloud.rgb, rgb)
    assert cloud.valid.all() and cloud.grid is None
    assert probe_cloud(path) == {"format": "pcd", "count": 2000, "bytes": path.stat().st_size}


def test_lzf_back_references_and_corruption():
    # literal "abc", then a back-reference of length 7 at distance 3 (overlapping copy)
    stream = bytes([2]) + b"abc" + bytes([(5 << 5) | 0, 2])
    assert lzf_decompress(stream, 10) == b"abcabcabca"
    with pytest.raises(ValueError):
        lzf_decompress(bytes([(5 << 5) | 0, 200]), 7)
    with pytest.raises(ValueError):
        lzf_decompress(stream, 11)


def test_truncated_and_corrupt_pcd(tmp_path):
    data = OFFICE.read_bytes()
    cut = tmp_path / "cut.pcd"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="truncated"):
        probe_cloud(cut)
    with pytest.raises(DataError, match="truncated"):
        read_cloud(cut)
    bad = tmp_path / "bad.pcd"
    head = data.index(b"DATA binary_compressed\n") + len("DATA binary_compressed\n")
    body = bytearray(data)
    body[head + 8: head + 4000] = bytes([0xFF]) * (4000 - 8)
    bad.write_bytes(bytes(body))
    with pytest.raises(DataError, match="corrupt"):
        read_cloud(bad)
    empty = tmp_path / "e.pcd"
    empty.write_bytes(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 0\nHEIGHT 1\n"
                      b"POINTS 0\nDATA ascii\n")
    with pytest.raises(DataError, match="zero points"):
        read_cloud(empty)


def test_e57_real_scan_with_intensity_and_colour():
    cloud = read_cloud(PUMP)
    ref = pye57.E57(str(PUMP)).read_scan(0, intensity=True, colors=True, ignore_missing_fields=True)
    assert len(cloud) == 155201 and cloud.valid.all()
    np.testing.assert_allclose(cloud.xyz[:, 0], ref["cartesianX"])
    np.testing.assert_array_equal(cloud.rgb[:, 1], ref["colorGreen"])
    np.testing.assert_allclose(cloud.intensity, ref["intensity"])
    assert probe_cloud(PUMP)["count"] == 155201


def test_e57_every_scan_with_its_pose(tmp_path):
    src = pye57.E57(str(PUMP)).read_scan_raw(0)
    part = {k: src[k][:3000] for k in ("cartesianX", "cartesianY", "cartesianZ", "intensity",
                                       "colorRed", "colorGreen", "colorBlue", "cartesianInvalidState")}
    part["cartesianInvalidState"] = part["cartesianInvalidState"].copy()
    part["cartesianInvalidState"][:5] = 2
    angle = np.deg2rad(30)
    quat = np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])  # w x y z, about z
    shift = np.array([10.0, -2.0, 0.5])
    path = tmp_path / "two.e57"
    with pye57.E57(str(path), mode="w") as out:
        out.write_scan_raw(part, name="a")
        out.write_scan_raw(part, name="b", rotation=quat, translation=shift)
    cloud = read_cloud(path)
    local = np.stack([part["cartesianX"], part["cartesianY"], part["cartesianZ"]], axis=1)
    rz = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    assert len(cloud) == 6000
    np.testing.assert_allclose(cloud.xyz[:3000], local, atol=1e-9)
    np.testing.assert_allclose(cloud.xyz[3000:], local @ rz.T + shift, atol=1e-6)
    assert cloud.dropped == {"invalid_state": 10} and not cloud.valid[3000:3005].any()
    assert probe_cloud(path)["count"] == 6000


def test_las_and_laz(tmp_path):
    xyz, rgb = _cloud(1000)
    xyz += [500000.0, 4000000.0, 100.0]
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets, header.scales = xyz.min(0), [0.001] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    las.red, las.green, las.blue = (rgb.astype(np.uint16) * 257).T
    las.intensity = np.arange(1000, dtype=np.uint16)
    for suffix in (".las", ".laz"):
        path = tmp_path / f"c{suffix}"
        las.write(str(path))
        cloud = read_cloud(path)
        np.testing.assert_allclose(cloud.xyz, xyz, atol=1e-3)
        np.testing.assert_array_equal(cloud.rgb, rgb)
        np.testing.assert_array_equal(cloud.intensity, np.arange(1000))
        assert probe_cloud(path) == {"format": suffix[1:], "count": 1000, "bytes": path.stat().st_size}
    path = tmp_path / "c.las"
    path.write_bytes(path.read_bytes()[:-500])
    for fn in (probe_cloud, read_cloud):
        with pytest.raises(DataError):
            fn(path)


def test_ply_cloud_colours_intensity_and_invalid_points(tmp_path):
    xyz, rgb = _cloud(300)
    xyz[7] = [np.nan, 0, 0]
    xyz[8, 2] = np.inf
    v = np.zeros(300, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "f4"), ("green", "f4"),
                             ("blue", "f4"), ("scalar_intensity", "f4"), ("nx", "f4")])
    v["x"], v["y"], v["z"] = xyz.T
    v["red"], v["green"], v["blue"] = (rgb / 255.0).T
    v["scalar_intensity"] = np.linspace(0, 1, 300)
    path = tmp_path / "c.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(path))
    cloud = read_cloud(path)
    assert len(cloud) == 300 and cloud.dropped == {"non_finite": 2}
    assert list(np.flatnonzero(~cloud.valid)) == [7, 8] and cloud.valid_xyz.shape == (298, 3)
    np.testing.assert_array_equal(cloud.rgb, rgb)
    np.testing.assert_allclose(cloud.intensity, np.linspace(0, 1, 300), atol=1e-6)
    v["x"] = np.nan
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(path))
    with pytest.raises(DataError, match="no valid points"):
        read_cloud(path)
    plyfile.PlyData([plyfile.PlyElement.describe(v[:0], "vertex")]).write(str(path))
    with pytest.raises(DataError, match="zero points"):
        read_cloud(path)
    with pytest.raises(DataError, match="zero points"):
        probe_cloud(path)


def test_ply_mesh_with_faces_reads_vertices(tmp_path):
    xyz, _ = _cloud(4)
    v = np.array([tuple(p) for p in xyz], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    f = np.array([([0, 1, 2],), ([1, 2, 3],)], dtype=[("vertex_indices", "i4", (3,))])
    path = tmp_path / "m.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"), plyfile.PlyElement.describe(f, "face")]).write(str(path))
    np.testing.assert_allclose(read_cloud(path).xyz, xyz, atol=1e-6)
    assert probe_cloud(path)["count"] == 4


def test_unknown_extension_missing_file_and_truncated_ply(tmp_path):
    with pytest.raises(DataError, match="unknown point cloud extension"):
        read_cloud(tmp_path / "c.xyz")
    with pytest.raises(DataError, match="unknown point cloud extension"):
        probe_cloud(tmp_path / "c.obj")
    with pytest.raises(DataError, match="does not exist"):
        read_cloud(tmp_path / "absent.ply")
    xyz, _ = _cloud(100)
    v = np.array([tuple(p) for p in xyz], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    path = tmp_path / "t.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(path))
    path.write_bytes(path.read_bytes()[:-10])
    for fn in (probe_cloud, read_cloud):
        with pytest.raises(DataError, match="truncated"):
            fn(path)


def test_probe_splat_real_and_truncated(tmp_path):
    assert probe_splat(FRUIT) == {"format": "ply", "encoding": "binary_little_endian", "count": 4721,
                                  "sh_degree": 3, "bytes": FRUIT.stat().st_size}
    cut = tmp_path / "cut.ply"
    cut.write_bytes(FRUIT.read_bytes()[:-1])
    with pytest.raises(DataError, match="truncated"):
        probe_splat(cut)
    xyz, _ = _cloud(10)
    v = np.array([tuple(p) for p in xyz], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    plain = tmp_path / "plain.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(plain))
    with pytest.raises(DataError, match="not a 3DGS PLY"):
        probe_splat(plain)
