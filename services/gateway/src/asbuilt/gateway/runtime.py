"""The gateway's runtime: settings, liveliness view, database, bus link and job supervisor, shared by the routes."""

from __future__ import annotations

from types import ModuleType
from typing import Any

from .live import LiveView
from .settings import GatewaySettings


class Gateway:
    """Everything a request handler needs; `bus` is an asbuilt.core.bus.Bus (or None when running without one)."""

    def __init__(self, settings: GatewaySettings, *, bus: Any = None, instance: str = "gateway") -> None:
        self.settings = settings
        self.bus = bus
        self.instance = instance
        self.live = LiveView()

    def route_modules(self) -> list[ModuleType]:
        """Modules with a `router` to include."""
        return []

    def start(self) -> None:
        """Start watching liveliness."""
        if self.bus is not None:
            self.bus.watch_liveliness(self.live.on_change)

    def close(self) -> None:
        """Stop background work."""
