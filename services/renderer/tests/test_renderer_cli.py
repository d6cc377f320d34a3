"""`asbuilt render` end to end: cameras.json in, NNN_rgb.png / NNN_depth.npy / NNN_alpha.npy out; bad files refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from asbuilt.renderer import torch_cpu
from asbuilt.renderer.gaussians import Gaussians


def _asbuilt(*args, cwd=None):
    env = {**os.environ, "ASBUILT_RENDERER_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "asbuilt.cli.main", *args], capture_output=True, text=True,
                          env=env, timeout=120, cwd=cwd)


def test_render_writes_numbered_files(tmp_path, fruit, fruit_path, fruit_camera_factory):
    cams = [fruit_camera_factory(48, 36), fruit_camera_factory(40, 30, fov_deg=30.0)]
    entries = [{"width": c.width, "height": c.height, "K": np.asarray(c.K).tolist(),
                "world_to_camera": np.asarray(c.world_to_camera).tolist()} for c in cams]
    entries[1]["background"] = [0.0, 0.0, 1.0]
    (tmp_path / "cameras.json").write_text(json.dumps(entries))
    out = tmp_path / "out"
    proc = _asbuilt("render", "--splat", str(fruit_path), "--cameras", str(tmp_path / "cameras.json"),
                    "--out", str(out), "--backend", "torch_cpu")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "000_alpha.npy", "000_depth.npy", "000_rgb.png", "001_alpha.npy", "001_depth.npy", "001_rgb.png"]
    g = Gaussians.from_splat(fruit)
    for i, cam in enumerate(cams):
        cam = cam.model_copy(update={"background": tuple(entries[i].get("background", (0, 0, 0)))})
        frame = torch_cpu.render(g, cam, want_ids=False)
        rgb = cv2.cvtColor(cv2.imread(str(out / f"{i:03d}_rgb.png")), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(rgb, frame.rgb_uint8())
        depth = np.load(out / f"{i:03d}_depth.npy")
        alpha = np.load(out / f"{i:03d}_alpha.npy")
        assert depth.dtype == np.float32 and alpha.dtype == np.float32
        np.testing.assert_allclose(depth, frame.depth_m, rtol=1e-6)
        np.testing.assert_allclose(alpha, frame.alpha, atol=1e-6)
    # The blue background shows where the second view is not covered.
    rgb1 = cv2.cvtColor(cv2.imread(str(out / "001_rgb.png")), cv2.COLOR_BGR2RGB)
    assert (rgb1[0, 0] == [0, 0, 255]).all()


@pytest.mark.parametrize("content,problem", [
    ("not json", "not readable JSON"),
    ("{}", "non-empty JSON list"),
    ('[{"width": 10}]', "camera 0 lacks height, K, world_to_camera"),
    ('[{"width": 10, "height": 10, "K": [[1,0,0],[0,1,0],[0,0,1]], "world_to_camera": '
     '[[1,0,0,NaN],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]', "finite"),
    ('[{"width": 10, "height": 10, "K": [[1,0,0],[0,1,0]], "world_to_camera": '
     '[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]', "camera 0 is invalid: K"),
])
def test_bad_camera_files_are_refused(tmp_path, fruit_path, content, problem):
    path = tmp_path / "cameras.json"
    path.write_text(content)
    proc = _asbuilt("render", "--splat", str(fruit_path), "--cameras", str(path), "--out", str(tmp_path / "o"))
    assert proc.returncode == 1
    assert problem in proc.stderr and str(path) in proc.stderr
    assert not (tmp_path / "o").exists()
