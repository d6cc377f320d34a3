"""Test helpers shared by every package's tests: a real zenoh router process on a free loopback port."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest

from .bus import Bus
from .net import free_port, wait_port
from .settings import BusSettings

__all__ = ["DATA_DIR", "free_port", "service_process", "wait_port", "zenoh_router"]


@pytest.fixture
def zenoh_router(monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """Start `python -m asbuilt.core.router` on a free port; sets ASBUILT_ZENOH_CONNECT; yields the endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "asbuilt.core.router", "--listen", endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "ASBUILT_ZENOH_CONNECT": endpoint},
    )
    try:
        wait_port(port)
        monkeypatch.setenv("ASBUILT_ZENOH_CONNECT", endpoint)
        yield endpoint
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


@contextlib.contextmanager
def service_process(service: str, env: dict[str, str] | None = None, *, timeout_s: float = 30.0) -> Iterator[tuple[subprocess.Popen, Bus]]:
    """Run `python -m asbuilt.<service>` and a client Bus; yields both once the service's token is live."""
    proc = subprocess.Popen(
        [sys.executable, "-m", f"asbuilt.{service}"],
        env={**os.environ, **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    bus = Bus(f"{service}-test", BusSettings())
    try:
        deadline = time.monotonic() + timeout_s
        while not bus.alive(service, timeout_s=0.5).get(service):
            if proc.poll() is not None:
                pytest.fail(f"{service} exited at start: {proc.stderr.read().decode()}")
            if time.monotonic() > deadline:
                pytest.fail(f"{service} did not declare its liveliness token within {timeout_s:g} s")
            time.sleep(0.1)
        yield proc, bus
    finally:
        bus.close()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


REPO_ROOT = Path(__file__).resolve().parents[4]
DATA_DIR = Path(os.environ.get("ASBUILT_TEST_DATA", REPO_ROOT / ".." / "shared" / "data"))
"""The real captures for tests: `../shared/data` beside the checkout, or $ASBUILT_TEST_DATA."""

