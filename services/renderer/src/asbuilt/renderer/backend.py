"""The renderer backend Protocol, the name -> module registry, and the `auto` choice."""

from __future__ import annotations

import importlib.util
from typing import Protocol

import numpy as np

from asbuilt.core.errors import BackendUnavailable, ConfigError
from asbuilt.core.messages import Camera
from asbuilt.core.registry import Registry

from .gaussians import Frame

BACKENDS: Registry["RenderBackend"] = Registry(
    "renderer",
    {
        "torch_cpu": "asbuilt.renderer.torch_cpu:TorchCpuBackend",
        "gsplat": "asbuilt.renderer.gsplat_backend:GsplatBackend",
    },
)
CHOICES = ("auto", *BACKENDS.names())


class RenderBackend(Protocol):
    """Draws Frames of prepared scenes; every backend draws the same pixels (up to float rounding)."""

    name: str

    def prepare(self, splat: object) -> object:
        """Turn an `asbuilt.core.scene.Splat` into this backend's resident scene (done once per scene)."""
        ...

    def render(self, scene: object, camera: Camera, attributes: np.ndarray | None = None,
               want_ids: bool = True) -> Frame:
        """Render one view; attributes (N, C) float32 per-Gaussian values or None."""
        ...


def gsplat_usable() -> bool:
    """True when torch sees a CUDA device and the gsplat package is installed."""
    import torch

    return bool(torch.cuda.is_available()) and importlib.util.find_spec("gsplat") is not None


def resolve(name: str) -> str:
    """The concrete backend name for `name` ('auto' -> gsplat where usable, else torch_cpu)."""
    if name == "auto":
        return "gsplat" if gsplat_usable() else "torch_cpu"
    if name not in BACKENDS.names():
        raise ConfigError(f"unknown renderer backend {name!r}; choose one of {', '.join(CHOICES)}")
    return name


def create_backend(name: str = "auto", **kwargs: object) -> RenderBackend:
    """Build the backend `name` (auto | torch_cpu | gsplat); an explicit gsplat without CUDA or without the
    package raises BackendUnavailable, never a silent switch."""
    concrete = resolve(name)
    if concrete == "gsplat":
        import torch

        if not torch.cuda.is_available():
            raise BackendUnavailable("renderer backend 'gsplat' needs a CUDA device and torch sees none; "
                                     "use ASBUILT_RENDERER_BACKEND=torch_cpu or auto")
    try:
        return BACKENDS.create(concrete, **kwargs)
    except BackendUnavailable:
        raise
    except ImportError as exc:
        raise BackendUnavailable(f"renderer backend {concrete!r} cannot load: {exc}; "
                                 "install the renderer's 'gsplat' extra (gsplat==1.5.3)") from exc
