"""Which service instances are alive, kept from liveliness token changes (the /readyz answer)."""

from __future__ import annotations

import threading

from asbuilt.core.keys import SERVICES


class LiveView:
    """Instances per service, updated by `on_change(service, instance, alive)` from the bus's liveliness watch."""

    def __init__(self, services: tuple[str, ...] = SERVICES) -> None:
        self.services = services
        self._lock = threading.Lock()
        self._live: dict[str, set[str]] = {s: set() for s in services}

    def on_change(self, service: str, instance: str, alive: bool) -> None:
        """Record that a token appeared (alive) or disappeared."""
        with self._lock:
            group = self._live.setdefault(service, set())
            if alive:
                group.add(instance)
            else:
                group.discard(instance)

    def snapshot(self) -> dict:
        """{"ready": every known service has >= 1 instance, "services": {name: {"instances": [...]}}}."""
        with self._lock:
            services = {name: {"instances": sorted(self._live.get(name, ()))} for name in self._live}
        ready = all(services[name]["instances"] for name in self.services)
        return {"ready": ready, "services": services}
