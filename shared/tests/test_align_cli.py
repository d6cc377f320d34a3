"""Tests of `asbuilt align` as a real process on the real E57 scan and a splat made from it."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from asbuilt.core.scene import Splat, read_cloud, write_splat
from asbuilt.core.testing import DATA_DIR

PUMP = DATA_DIR / "pye57_pumpA" / "pumpAVisualReferenceImage.e57"


def _asbuilt(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "asbuilt.cli.main", *args], capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A splat whose centres are the scan seen in another similarity frame: x_splat = s R x_cloud + t."""
    tmp = tmp_path_factory.mktemp("align_cli")
    cloud = read_cloud(PUMP).valid_xyz
    rng = np.random.default_rng(9)
    part = cloud[rng.choice(len(cloud), 20_000, replace=False)]
    rot = Rotation.from_euler("zyx", [35, -10, 5], degrees=True).as_matrix()
    s, t = 0.4, np.array([1.0, -2.0, 0.5])
    means = (s * (part + rng.normal(0, 0.003, part.shape)) @ rot.T + t).astype(np.float32)
    n = len(means)
    quats = np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1))
    splat = Splat(means=means, quats=quats, scales=np.full((n, 3), 0.01, np.float32),
                  opacities=np.full(n, 0.8, np.float32), sh=np.zeros((n, 1, 3), np.float32), sh_degree=0)
    write_splat(tmp / "splat.ply", splat)
    picks = rng.choice(n, 5, replace=False)
    (tmp / "anchors.json").write_text(json.dumps(
        {"pairs": [{"splat": means[i].tolist(), "cloud": part[i].tolist()} for i in picks]}))
    return tmp, s, rot, t


def test_align_command_writes_alignment_json(scene):
    tmp, s, rot, t = scene
    out = tmp / "alignment.json"
    proc = _asbuilt("align", "--splat", str(tmp / "splat.ply"), "--cloud", str(PUMP),
                    "--anchors", str(tmp / "anchors.json"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert set(doc) == {"scale", "rotation", "translation", "matrix", "rmse", "fitness", "method"}
    assert doc["method"] == "anchors+icp"
    assert abs(doc["scale"] * s - 1) < 0.005
    np.testing.assert_allclose(np.array(doc["rotation"]), rot.T, atol=np.radians(0.5))
    np.testing.assert_allclose(np.array(doc["translation"]), -rot.T @ t / s, atol=0.02)
    assert doc["fitness"] > 0.9
    line = proc.stdout.strip()
    assert line.count("\n") == 0 and "scale" in line and "rmse" in line and "fitness" in line and "anchors+icp" in line


@pytest.mark.parametrize("content, problem", [
    ("{not json", "not valid JSON"),
    ('{"pairs": [{"splat": [0, 0], "cloud": [0, 0, 0]}]}', "pairs[0].splat must be a list of 3"),
    ('{"points": []}', '"pairs"'),
    ('{"pairs": [{"splat": [0, 0, 0], "cloud": [0, 0, 0]}, {"splat": [1, 0, 0], "cloud": [1, 0, 0]}]}',
     "at least 3 anchor pairs"),
])
def test_align_command_rejects_bad_anchors(scene, content, problem):
    tmp, *_ = scene
    bad = tmp / "bad_anchors.json"
    bad.write_text(content)
    out = tmp / "never.json"
    proc = _asbuilt("align", "--splat", str(tmp / "splat.ply"), "--cloud", str(PUMP), "--anchors", str(bad),
                    "--out", str(out))
    assert proc.returncode == 1
    assert problem in proc.stderr and "error" in proc.stderr
    assert not out.exists()


def test_align_command_reports_unreadable_cloud(scene, tmp_path):
    tmp, *_ = scene
    broken = tmp_path / "scan.e57"
    broken.write_bytes(PUMP.read_bytes()[:5000])
    proc = _asbuilt("align", "--splat", str(tmp / "splat.ply"), "--cloud", str(broken), "--out",
                    str(tmp_path / "a.json"))
    assert proc.returncode == 1 and "scan.e57" in proc.stderr
