"""Settings of the renderer service: backend choice, scene cache size and rasteriser knobs."""

from __future__ import annotations

from pydantic import Field, field_validator

from asbuilt.core.settings import ServiceSettings

from .backend import CHOICES


class RendererSettings(ServiceSettings):
    """Bus settings keep the ASBUILT_ prefix; the renderer's own fields read ASBUILT_RENDERER_<NAME>."""

    backend: str = Field("auto", validation_alias="ASBUILT_RENDERER_BACKEND")
    """auto (gsplat where CUDA and gsplat are present, else torch_cpu) | torch_cpu | gsplat."""
    device: str = Field("cpu", validation_alias="ASBUILT_RENDERER_DEVICE")
    """torch device for torch_cpu (cpu, or cuda:N to run the same rasteriser on a GPU)."""
    cache_size: int = Field(4, ge=1, validation_alias="ASBUILT_RENDERER_CACHE_SIZE")
    """Scenes kept loaded, least recently used evicted first."""
    chunk: int = Field(64, ge=1, le=4096, validation_alias="ASBUILT_RENDERER_CHUNK")
    """Gaussians per tile composited per batched step."""
    threads: int = Field(0, ge=0, validation_alias="ASBUILT_RENDERER_THREADS")
    """torch intra-op threads (0 = torch's default)."""
    workers: int = Field(1, ge=1, le=64, validation_alias="ASBUILT_RENDERER_WORKERS")
    """Python threads compositing tile groups in parallel (use with THREADS=1 on shared cores)."""
    max_pixels: int = Field(4096 * 4096, ge=1, validation_alias="ASBUILT_RENDERER_MAX_PIXELS")
    """Largest width * height a request may ask for."""

    @field_validator("backend")
    @classmethod
    def _backend(cls, v: str) -> str:
        if v not in CHOICES:
            raise ValueError(f"ASBUILT_RENDERER_BACKEND must be one of {', '.join(CHOICES)}, got {v!r}")
        return v

    def backend_kwargs(self) -> dict[str, object]:
        """Keyword arguments every backend factory takes."""
        kw: dict[str, object] = {"chunk": self.chunk, "threads": self.threads, "workers": self.workers}
        if self.device != "cpu":
            kw["device"] = self.device
        return kw
