"""Process runtime shared by every service: logging, bus, liveliness, health, clean shutdown on signals or when
the supervising stack is gone."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import uuid
from typing import Callable, TypeVar

from . import __name__ as _pkg
from .bus import Bus
from .errors import AsbuiltError, NotImplementedCapability
from .keys import HEALTH, INSTANCE_HEALTH
from .lifetime import wait_for_stop
from .logging import get_logger, setup_logging
from .messages.common import Health
from .settings import ServiceSettings

S = TypeVar("S", bound=ServiceSettings)
log = get_logger(_pkg + ".service")


def not_implemented(capability: str) -> Callable[[object], object]:
    """A handler that always answers an explicit 'not implemented' error for `capability`."""

    def _handler(_req: object) -> object:
        raise NotImplementedCapability(f"{capability} is not implemented yet")

    return _handler


def run_service(
    name: str,
    settings_cls: type[S],
    setup: Callable[[Bus, S], object],
    *,
    backend: Callable[[S], str] = lambda s: "",
    capabilities: list[str] | None = None,
) -> int:
    """Run one service process until SIGTERM/SIGINT; returns the exit code (2 for start-up failures)."""
    try:
        settings = settings_cls()
    except Exception as exc:
        sys.stderr.write(f"{name}: invalid settings: {exc}\n")
        return 2
    instance = settings.instance_id or f"{name}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    setup_logging(name, instance, settings.log_level)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        bus = Bus(name, settings, instance=instance)
    except AsbuiltError as exc:
        log.error(exc.message)
        sys.stderr.write(exc.message + "\n")
        return 2
    started = time.time()
    try:
        extra = setup(bus, settings)
        health = lambda _req: Health(  # noqa: E731
            service=name,
            instance=instance,
            backend=backend(settings),
            capabilities=capabilities or [],
            uptime_s=time.time() - started,
        )
        bus.serve(HEALTH.at(service=name), health, inline=True)
        bus.serve(INSTANCE_HEALTH.at(service=name, instance=instance), health, inline=True)
        bus.declare_liveliness()
        log.info("ready", extra={"fields": {"backend": backend(settings)}})
        why = wait_for_stop(stop)
        log.info("stopping", extra={"fields": {"reason": why}})
        closer = getattr(extra, "close", None)
        if callable(closer):
            closer()
    except AsbuiltError as exc:
        log.error(exc.message)
        sys.stderr.write(f"{name}: {exc.message}\n")
        return 2
    finally:
        bus.close()
    return 0
