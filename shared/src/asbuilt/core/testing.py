"""Test helpers shared by every package's tests: a real zenoh router process on a free loopback port."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Iterator

import pytest

from .net import free_port, wait_port

__all__ = ["free_port", "wait_port", "zenoh_router"]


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
