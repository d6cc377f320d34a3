"""Wiring of the renderer process: settings -> backend -> service -> bus endpoints."""

from __future__ import annotations

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.logging import get_logger
from asbuilt.core.service import run_service

from .backend import create_backend, resolve
from .service import RendererService
from .settings import RendererSettings

log = get_logger(__name__)


def setup(bus: Bus, settings: RendererSettings) -> RendererService:
    """Build the chosen backend and serve RENDER and ALIGN."""
    backend = create_backend(settings.backend, **settings.backend_kwargs())
    service = RendererService(backend, cache_size=settings.cache_size, max_pixels=settings.max_pixels)
    bus.serve(keys.RENDER, service.render)
    bus.serve(keys.ALIGN, service.align)
    log.info("renderer backend %s (asked for %s)", backend.name, settings.backend)
    return service


def main() -> int:
    """Run the renderer service until SIGTERM/SIGINT."""
    return run_service("renderer", RendererSettings, setup, backend=lambda s: resolve(s.backend),
                       capabilities=["render", "align"])
