"""Wires the gateway service: settings -> runtime -> bus, and serves the HTTP app with uvicorn in a thread."""

from __future__ import annotations

import socket
import sys
import threading

import uvicorn

from asbuilt.core.bus import Bus
from asbuilt.core.errors import ConfigError
from asbuilt.core.logging import get_logger
from asbuilt.core.service import run_service

from .app import create_app
from .runtime import Gateway
from .settings import GatewaySettings

log = get_logger(__name__)


class HttpServer:
    """uvicorn serving the app on an already bound socket, in a background thread."""

    def __init__(self, gw: Gateway) -> None:
        s = gw.settings
        family = socket.AF_INET6 if ":" in s.host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)  # proto set so asyncio enables TCP_NODELAY
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((s.host, s.port))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(
                f"gateway: cannot listen on {s.host}:{s.port} ({exc.strerror}); "
                "set ASBUILT_GATEWAY_HOST / ASBUILT_GATEWAY_PORT"
            ) from exc
        self.sock.listen(1024)
        self.sock.set_inheritable(True)
        config = uvicorn.Config(
            create_app(gw), log_config=None, access_log=False, lifespan="off", timeout_graceful_shutdown=3
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, name="gateway-http", daemon=True)

    @property
    def port(self) -> int:
        """The bound TCP port (useful with port 0)."""
        return self.sock.getsockname()[1]

    def start(self) -> None:
        """Serve in the background."""
        self.thread.start()

    def close(self) -> None:
        """Stop accepting, finish in-flight requests briefly, and join."""
        self.server.should_exit = True
        self.thread.join(5)
        self.sock.close()


class Running:
    """What setup returns: closes the HTTP server and the runtime on shutdown."""

    def __init__(self, gw: Gateway, http: HttpServer) -> None:
        self.gw = gw
        self.http = http

    def close(self) -> None:
        self.http.close()
        self.gw.close()


def setup(bus: Bus, settings: GatewaySettings) -> Running:
    """Start the runtime (liveliness watch, database, event log, supervisor) and the HTTP server."""
    gw = Gateway(settings, bus=bus, instance=bus.instance)
    gw.start()
    http = HttpServer(gw)
    http.start()
    if not settings.token_map:
        log.warning("running without authentication: no ASBUILT_TOKENS set; serving loopback only")
    log.info("http listening", extra={"fields": {"host": settings.host, "port": http.port}})
    return Running(gw, http)


def main() -> int:
    """Run the gateway process until SIGTERM/SIGINT."""
    return run_service("gateway", GatewaySettings, setup, capabilities=["http"])


if __name__ == "__main__":
    sys.exit(main())
