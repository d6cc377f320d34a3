"""The renderer as a real process on a real zenoh router: RENDER and ALIGN round trips and typed errors."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from asbuilt.core import codec, keys
from asbuilt.core.errors import InputError, NotFound
from asbuilt.core.messages import RenderRequest, RenderResult, SceneRef
from asbuilt.core.testing import service_process
from asbuilt.renderer import torch_cpu
from asbuilt.renderer.gaussians import Gaussians


@pytest.fixture
def renderer(zenoh_router):
    env = {"ASBUILT_RENDERER_BACKEND": "torch_cpu", "ASBUILT_RENDERER_THREADS": "1"}
    with service_process("renderer", env) as (_proc, bus):
        yield bus


def test_render_round_trip_matches_local_render(renderer, fruit, fruit_path, fruit_camera_factory):
    cam = fruit_camera_factory(64, 48)
    n = len(fruit)
    labels = np.zeros((n, 3), np.float32)
    labels[np.arange(n), np.arange(n) % 3] = 1.0
    req = RenderRequest(scene=SceneRef(scan_id="fruit", splat_path=str(fruit_path)), camera=cam,
                        attributes=labels, attribute_names=["a", "b", "c"])
    res = renderer.request(keys.RENDER, req, timeout_s=30)
    assert isinstance(res, RenderResult) and res.backend == "torch_cpu"
    assert res.camera == cam
    local = torch_cpu.render(Gaussians.from_splat(fruit), cam, attributes=__import__("torch").from_numpy(labels))
    np.testing.assert_array_equal(res.rgb, local.rgb_uint8())
    np.testing.assert_allclose(res.depth_m, local.depth_m, rtol=1e-6)
    np.testing.assert_allclose(res.alpha, local.alpha, atol=1e-6)
    np.testing.assert_allclose(res.attributes, local.attributes, atol=1e-6)
    np.testing.assert_array_equal(res.max_weight_id, local.max_weight_id)
    assert (res.alpha > 0.5).mean() > 0.3


def test_bad_requests_get_typed_errors(renderer, fruit_path, fruit_camera_factory, tmp_path):
    cam = fruit_camera_factory(32, 24)
    scene = SceneRef(scan_id="fruit", splat_path=str(fruit_path))
    with pytest.raises(InputError, match="rows but the scene has 4721"):
        renderer.request(keys.RENDER, RenderRequest(scene=scene, camera=cam, attributes=np.zeros((5, 1), np.float32)),
                         timeout_s=30)
    with pytest.raises(NotFound):
        renderer.request(keys.RENDER, RenderRequest(scene=SceneRef(scan_id="x", splat_path=str(tmp_path / "no.ply")),
                                                    camera=cam), timeout_s=30)
    # A NaN pose cannot be built as a Camera here; send the raw message to check the service refuses it.
    raw = RenderRequest(scene=scene, camera=cam).model_dump(mode="python")
    raw["camera"]["world_to_camera"] = [[float("nan")] * 4] * 3 + [[0.0, 0.0, 0.0, 1.0]]
    reply = next(iter(renderer.session.get(keys.RENDER.key, payload=codec.encode(raw), timeout=30)))
    assert reply.err is not None
    err = codec.decode(reply.err.payload.to_bytes())
    assert err["code"] == "invalid_input" and "finite" in err["message"]
    raw["camera"]["world_to_camera"] = np.eye(4).tolist()
    raw["camera"]["width"] = 0
    reply = next(iter(renderer.session.get(keys.RENDER.key, payload=codec.encode(raw), timeout=30)))
    assert codec.decode(reply.err.payload.to_bytes())["code"] == "invalid_input"


def test_explicit_gsplat_without_cuda_fails_at_start(zenoh_router):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: gsplat may start")
    env = {**os.environ, "ASBUILT_ZENOH_CONNECT": zenoh_router, "ASBUILT_RENDERER_BACKEND": "gsplat"}
    proc = subprocess.run([sys.executable, "-m", "asbuilt.renderer"], env=env, capture_output=True, timeout=60)
    assert proc.returncode == 2
    assert b"CUDA" in proc.stderr
