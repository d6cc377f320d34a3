"""The gateway's runtime: settings, liveliness view, database, blob store, bus link and job supervisor."""

from __future__ import annotations

from types import ModuleType
from typing import Any

from .db import Database
from .live import LiveView
from .settings import GatewaySettings
from .storage import BlobStore
from .supervisor import Supervisor


class Gateway:
    """Everything a request handler needs; `bus` is an asbuilt.core.bus.Bus (None: no orchestrator reachable)."""

    def __init__(self, settings: GatewaySettings, *, bus: Any = None, instance: str = "gateway") -> None:
        self.settings = settings
        self.bus = bus
        self.instance = instance
        self.tokens = settings.token_map
        self.live = LiveView()
        root = settings.root
        root.mkdir(parents=True, exist_ok=True)
        self.db = Database(root / "gateway.sqlite3")
        self.blobs = BlobStore(root)
        self.jobs_root = root / "jobs"
        self.jobs_root.mkdir(exist_ok=True)
        self.supervisor = Supervisor(settings, self.db, bus)

    def route_modules(self) -> list[ModuleType]:
        """Modules with a `router` to include."""
        from . import events, jobs, scans

        return [scans, jobs, events]

    def start(self) -> None:
        """Watch liveliness, subscribe to job events, reconcile jobs left from before."""
        if self.bus is not None:
            self.bus.watch_liveliness(self.live.on_change)
        self.supervisor.start()

    def close(self) -> None:
        """Stop background work and close the database."""
        self.supervisor.close()
        self.db.close()
