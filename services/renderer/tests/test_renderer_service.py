"""Renderer service logic without the bus: scene cache, request checks, RENDER results, ALIGN."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.errors import InputError, NotFound
from asbuilt.core.messages import AlignRequest, AnchorPair, RenderRequest, SceneRef
from asbuilt.renderer.backend import create_backend
from asbuilt.renderer.service import RendererService


@pytest.fixture
def service():
    return RendererService(create_backend("torch_cpu"), cache_size=2)


def _req(path, cam, scan="s1", **kw):
    return RenderRequest(scene=SceneRef(scan_id=scan, splat_path=str(path)), camera=cam, **kw)


def test_render_result_types_and_cache(service, fruit_path, fruit_camera_factory):
    cam = fruit_camera_factory(48, 36)
    n = 4721
    attrs = np.zeros((n, 2), np.float32)
    attrs[:, 0] = 1.0
    res = service.render(_req(fruit_path, cam, attributes=attrs, attribute_names=["ones", "zeros"]))
    assert res.rgb.dtype == np.uint8 and res.rgb.shape == (36, 48, 3)
    assert res.depth_m.dtype == np.float32 and res.alpha.dtype == np.float32
    assert res.attributes.shape == (36, 48, 2) and res.attribute_names == ["ones", "zeros"]
    np.testing.assert_allclose(res.attributes[..., 0], res.alpha, atol=1e-5)
    assert (res.attributes[..., 1] == 0).all()
    assert res.max_weight_id.dtype == np.int32 and res.max_weight_id.max() < n
    assert res.backend == "torch_cpu" and res.elapsed_ms > 0
    service.render(_req(fruit_path, cam))
    assert service.cache.loads == 1
    service.render(_req(fruit_path, cam, scan="s2"))
    service.render(_req(fruit_path, cam, scan="s3"))
    assert "s1" not in service.cache and service.cache.loads == 3


def test_bad_requests_are_rejected(service, fruit_path, fruit_camera_factory, tmp_path):
    cam = fruit_camera_factory(16, 12)
    with pytest.raises(InputError, match="4721 Gaussians"):
        service.render(_req(fruit_path, cam, attributes=np.zeros((10, 1), np.float32)))
    with pytest.raises(InputError, match="channels"):
        service.render(_req(fruit_path, cam, attributes=np.zeros((4721, 2), np.float32), attribute_names=["a"]))
    with pytest.raises(InputError, match="NaN"):
        service.render(_req(fruit_path, cam, attributes=np.full((4721, 1), np.nan, np.float32)))
    with pytest.raises(InputError, match="2-D"):
        service.render(_req(fruit_path, cam, attributes=np.zeros(4721, np.float32)))
    with pytest.raises(NotFound, match="not found"):
        service.render(_req(tmp_path / "missing.ply", cam))
    broken = tmp_path / "broken.ply"
    broken.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n")
    with pytest.raises(InputError):
        service.render(_req(broken, cam, scan="broken"))
    small = RendererService(create_backend("torch_cpu"), max_pixels=100)
    with pytest.raises(InputError, match="exceeds"):
        small.render(_req(fruit_path, cam))


def test_camera_model_rejects_zero_size_and_nan():
    from pydantic import ValidationError

    from asbuilt.core.messages import Camera

    with pytest.raises(ValidationError, match="image size"):
        Camera(width=0, height=10, K=np.eye(3), world_to_camera=np.eye(4))
    pose = np.eye(4)
    pose[0, 3] = np.nan
    with pytest.raises(ValidationError, match="finite"):
        Camera(width=10, height=10, K=np.eye(3), world_to_camera=pose)


def test_align_recovers_a_known_similarity(service, fruit, fruit_path, tmp_path):
    from plyfile import PlyData, PlyElement

    rng = np.random.default_rng(0)
    angle = np.radians(25)
    R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    s, t = 2.0, np.array([1.0, -3.0, 0.5])
    cloud = s * fruit.means.astype(np.float64) @ R.T + t + rng.normal(0, 1e-4, fruit.means.shape)
    path = tmp_path / "cloud.ply"
    vertex = np.empty(len(cloud), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    vertex["x"], vertex["y"], vertex["z"] = cloud.T
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(path))
    anchors = [AnchorPair(splat=tuple(map(float, p)), cloud=tuple(map(float, s * R @ p + t)))
               for p in fruit.means[[0, 1000, 2000, 3000]].astype(np.float64)]
    res = service.align(AlignRequest(scene=SceneRef(scan_id="a", splat_path=str(fruit_path), cloud_path=str(path)),
                                     anchors=anchors))
    assert res.scale == pytest.approx(2.0, rel=1e-2)
    np.testing.assert_allclose(np.asarray(res.rotation), R, atol=1e-2)
    with pytest.raises(InputError, match="cloud_path"):
        service.align(AlignRequest(scene=SceneRef(scan_id="a", splat_path=str(fruit_path))))
