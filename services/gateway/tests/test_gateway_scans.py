"""Scan uploads through real HTTP: valid files of several formats, and every kind of broken upload."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest
from gateway_testkit import upload, write_cloud, write_splat

from asbuilt.core.testing import DATA_DIR

DATA = DATA_DIR
PCD = DATA / "pcl_kinect_frames" / "office1.pcd"
E57 = DATA / "pye57_pumpA" / "pumpAVisualReferenceImage.e57"


def _stored_files(root: Path) -> set[Path]:
    return {p for p in (root / "data" / "gateway" / "blobs").rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("files")
    anchors = d / "anchors.json"
    anchors.write_text(json.dumps({"pairs": [{"splat": [0, 0, 0], "cloud": [1, 1, 1]}, {"splat": [1, 0, 0], "cloud": [2, 1, 1]}]}))
    return {"splat": write_splat(d / "splat.ply"), "cloud": write_cloud(d / "cloud.ply"), "anchors": anchors, "dir": d}


def test_upload_then_get(stack, files) -> None:
    r = upload(stack.client, files["splat"], files["cloud"], files["anchors"])
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == f"/v1/scans/{body['id']}"
    assert body["splat"]["bytes"] == files["splat"].stat().st_size
    assert body["cloud"]["format"] == "ply"
    assert body["anchors"]["info"]["pairs"] == 2
    got = stack.client.get(f"/v1/scans/{body['id']}")
    assert got.status_code == 200
    assert got.json()["cloud"]["sha256"] == body["cloud"]["sha256"]
    again = upload(stack.client, files["splat"], files["cloud"], files["anchors"])
    assert again.json()["id"] == body["id"]
    import hashlib

    assert body["splat"]["sha256"] == hashlib.sha256(files["splat"].read_bytes()).hexdigest()
    stored = [p for p in _stored_files(stack.tmp) if body["splat"]["sha256"] in p.name]
    assert len(stored) == 1 and stored[0].read_bytes() == files["splat"].read_bytes()


@pytest.mark.skipif(not (PCD.is_file() and E57.is_file()), reason="shared data not present")
def test_upload_real_pcd_and_e57_captures_and_a_las_file(stack, files) -> None:
    import laspy
    import numpy as np

    for path, fmt, count in ((PCD, "pcd", 640 * 480), (E57, "e57", 155201)):
        r = upload(stack.client, files["splat"], path)
        assert r.status_code == 201, r.text
        assert r.json()["cloud"]["format"] == fmt
        assert r.json()["cloud"]["info"]["count"] == count
    las = laspy.create(point_format=3, file_version="1.2")
    xyz = np.random.default_rng(2).uniform(0, 5, (300, 3))
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    path = files["dir"] / "cloud.las"
    las.write(str(path))
    r = upload(stack.client, files["splat"], path)
    assert r.status_code == 201, r.text
    assert r.json()["cloud"]["format"] == "las" and r.json()["cloud"]["info"]["count"] == 300
    truncated = files["dir"] / "cut.las"
    truncated.write_bytes(path.read_bytes()[:-1000])
    r = upload(stack.client, files["splat"], truncated)
    assert r.status_code == 422 and r.json()["part"] == "cloud"


def test_unknown_scan_is_404_problem(stack) -> None:
    r = stack.client.get("/v1/scans/scan-nope")
    assert r.status_code == 404
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["status"] == 404


@pytest.mark.parametrize(
    "case, part, needle",
    [
        ("empty_cloud", "cloud", "empty"),
        ("truncated_splat", "splat", ""),
        ("truncated_cloud", "cloud", ""),
        ("png_as_cloud", "cloud", "format"),
        ("text_as_splat", "splat", "PLY"),
        ("bad_anchors", "anchors", "pair 0"),
        ("missing_cloud", "cloud", "missing"),
    ],
)
def test_broken_upload_is_422_naming_part_and_stores_nothing(stack, files, case, part, needle) -> None:
    d: Path = files["dir"]
    splat, cloud, anchors = files["splat"], files["cloud"], None
    bad = d / f"{case}.bin"
    if case == "empty_cloud":
        bad.write_bytes(b"")
        cloud = bad
    elif case == "truncated_splat":
        bad.write_bytes(splat.read_bytes()[: splat.stat().st_size - 100])
        splat = bad
    elif case == "truncated_cloud":
        bad.write_bytes(cloud.read_bytes()[: cloud.stat().st_size // 2])
        cloud = bad
    elif case == "png_as_cloud":
        bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 100)
        cloud = bad
    elif case == "text_as_splat":
        bad.write_bytes(b"hello, this is not a splat\n")
        splat = bad
    elif case == "bad_anchors":
        bad.write_text(json.dumps({"pairs": [{"splat": [0, 0], "cloud": [1, 1, 1]}]}))
        anchors = bad
    before = _stored_files(stack.tmp)
    if case == "missing_cloud":
        r = stack.client.post("/v1/scans", files={"splat": ("s.ply", splat.read_bytes())})
    else:
        r = upload(stack.client, splat, cloud, anchors)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["part"] == part
    assert needle in body["detail"]
    assert body["detail"].startswith(part)
    assert _stored_files(stack.tmp) == before


def test_wrong_content_type_is_415(stack) -> None:
    r = stack.client.post("/v1/scans", json={"splat": "x"})
    assert r.status_code == 415
    assert r.json()["type"].endswith("unsupported-media-type")


def test_unexpected_part_is_422(stack, files) -> None:
    r = stack.client.post("/v1/scans", files={"splat": ("s.ply", files["splat"].read_bytes()), "extra": ("x", b"1")})
    assert r.status_code == 422
    assert "extra" in r.json()["detail"]


def test_oversized_upload_is_413_and_stores_nothing(tmp_path, start_gateway, files) -> None:
    gw = start_gateway(data_dir=tmp_path / "data", ASBUILT_GATEWAY_MAX_UPLOAD_BYTES="20000")
    big = write_cloud(tmp_path / "big.ply", n=5000)
    with httpx.Client(base_url=gw.url, timeout=10) as client:
        r = upload(client, files["splat"], big)
        assert r.status_code == 413, r.text
        assert r.json()["limit"] == 20000

        def chunks():
            boundary = b"--xyz\r\n"
            yield boundary + b'Content-Disposition: form-data; name="splat"; filename="s.ply"\r\n\r\n'
            yield files["splat"].read_bytes() + b"\r\n"
            yield boundary + b'Content-Disposition: form-data; name="cloud"; filename="c.ply"\r\n\r\n'
            for _ in range(40):
                yield b"\x00" * 1000
            yield b"\r\n--xyz--\r\n"

        streamed = client.post("/v1/scans", content=chunks(), headers={"content-type": "multipart/form-data; boundary=xyz"})
        assert streamed.status_code == 413
    blobs = tmp_path / "data" / "gateway" / "blobs"
    assert not [p for p in blobs.rglob("*") if p.is_file()]
