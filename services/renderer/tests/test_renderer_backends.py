"""Backend choice: auto, explicit names, no silent switch; gsplat parity where a GPU exists."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asbuilt.core.errors import BackendUnavailable, ConfigError
from asbuilt.renderer.backend import create_backend, gsplat_usable, resolve


def test_auto_picks_torch_cpu_without_cuda():
    if gsplat_usable():
        assert resolve("auto") == "gsplat"
    else:
        assert resolve("auto") == "torch_cpu"
        assert create_backend("auto").name == "torch_cpu"


def test_explicit_gsplat_without_cuda_is_an_error():
    if torch.cuda.is_available():
        pytest.skip("CUDA present")
    with pytest.raises(BackendUnavailable, match="CUDA"):
        create_backend("gsplat")


def test_unknown_backend_is_a_config_error():
    with pytest.raises(ConfigError, match="torch_cpu"):
        create_backend("vulkan")


def test_settings_refuse_unknown_backend(monkeypatch):
    from pydantic import ValidationError

    from asbuilt.renderer.settings import RendererSettings

    monkeypatch.setenv("ASBUILT_RENDERER_BACKEND", "opengl")
    with pytest.raises(ValidationError, match="ASBUILT_RENDERER_BACKEND"):
        RendererSettings()


@pytest.mark.gpu
def test_gsplat_matches_torch_cpu(fruit, fruit_camera_factory):
    if not gsplat_usable():
        pytest.skip("needs CUDA and the renderer's gsplat extra")
    cam = fruit_camera_factory(160, 120)
    cpu = create_backend("torch_cpu")
    gpu = create_backend("gsplat")
    attrs = np.random.default_rng(0).random((len(fruit), 2)).astype(np.float32)
    a = cpu.render(cpu.prepare(fruit), cam, attrs)
    b = gpu.render(gpu.prepare(fruit), cam, attrs)
    mse = float(((np.clip(a.rgb, 0, 1) - np.clip(b.rgb, 0, 1)) ** 2).mean())
    assert 10 * np.log10(1 / max(mse, 1e-12)) >= 40
    m = a.alpha > 0.5
    np.testing.assert_allclose(b.depth_m[m], a.depth_m[m], rtol=0.01)
    np.testing.assert_allclose(b.attributes, a.attributes, atol=2e-2)
    assert (a.max_weight_id == b.max_weight_id).mean() > 0.95
