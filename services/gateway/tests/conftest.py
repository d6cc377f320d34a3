"""Fixtures for gateway tests: a real zenoh router, gateway processes on free ports, an HTTP client."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import httpx
import pytest

from asbuilt.core.testing import free_port, zenoh_router  # noqa: F401

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # test helpers (gateway_testkit) import by name under --import-mode=importlib


class Proc:
    """A child process started by a test, stopped (and reaped) at the end."""

    def __init__(self, args: list[str], env: dict[str, str], log_path: Path) -> None:
        self.args = args
        self.env = env
        self.log_path = log_path
        self.log = open(log_path, "ab")
        self.popen = subprocess.Popen(args, env=env, stdout=self.log, stderr=subprocess.STDOUT)

    def kill9(self) -> None:
        """SIGKILL and reap."""
        self.popen.send_signal(signal.SIGKILL)
        self.popen.wait(10)

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after 5 s."""
        if self.popen.poll() is None:
            self.popen.terminate()
            try:
                self.popen.wait(5)
            except subprocess.TimeoutExpired:
                self.kill9()
        self.log.close()

    def output(self) -> str:
        """Everything the process wrote so far."""
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text(errors="replace")


class GatewayProc(Proc):
    """`python -m asbuilt.gateway` on a free port; `url` is its base URL."""

    def __init__(self, env: dict[str, str], log_path: Path, port: int) -> None:
        super().__init__([sys.executable, "-m", "asbuilt.gateway"], env, log_path)
        self.port = port
        self.url = f"http://127.0.0.1:{port}"

    def wait_live(self, timeout_s: float = 20.0) -> None:
        """Block until /livez answers."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.popen.poll() is not None:
                raise RuntimeError(f"gateway exited with {self.popen.returncode}:\n{self.output()}")
            try:
                if httpx.get(self.url + "/livez", timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise TimeoutError(f"gateway did not answer /livez in {timeout_s} s:\n{self.output()}")


def gateway_env(router: str, data_dir: Path, port: int, **extra: str) -> dict[str, str]:
    """Environment for a gateway child process."""
    env = {
        **os.environ,
        "ASBUILT_ZENOH_CONNECT": router,
        "ASBUILT_DATA_DIR": str(data_dir),
        "ASBUILT_GATEWAY_PORT": str(port),
        "ASBUILT_GATEWAY_RECONCILE_INTERVAL_S": "0.5",
        "ASBUILT_GATEWAY_UNKNOWN_GRACE_S": "1.5",
        "ASBUILT_GATEWAY_SUBMIT_TIMEOUT_S": "2",
    }
    env.pop("ASBUILT_TOKENS", None)
    env.update(extra)
    return env


@pytest.fixture
def start_gateway(zenoh_router: str, tmp_path: Path) -> Iterator:  # noqa: F811
    """Factory: start_gateway(data_dir=None, port=None, **env) -> GatewayProc, live; all stopped at the end."""
    procs: list[Proc] = []

    def _start(data_dir: Path | None = None, port: int | None = None, **extra: str) -> GatewayProc:
        port = port or free_port()
        data = data_dir or tmp_path / "data"
        proc = GatewayProc(gateway_env(zenoh_router, data, port, **extra), tmp_path / f"gateway-{port}.log", port)
        procs.append(proc)
        proc.wait_live()
        return proc

    yield _start
    for p in procs:
        p.stop()


@pytest.fixture
def start_proc(zenoh_router: str, tmp_path: Path) -> Iterator:  # noqa: F811
    """Factory: start_proc(args, **env) -> Proc connected to the test router; all stopped at the end."""
    procs: list[Proc] = []

    def _start(args: list[str], name: str = "proc", **extra: str) -> Proc:
        env = {**os.environ, "ASBUILT_ZENOH_CONNECT": zenoh_router, **extra}
        proc = Proc(args, env, tmp_path / f"{name}-{len(procs)}.log")
        procs.append(proc)
        return proc

    yield _start
    for p in procs:
        p.stop()


def start_router(tmp: Path) -> tuple[Proc, str]:
    """A zenoh router process on a free port (for module-scoped stacks; per-test code uses `zenoh_router`)."""
    from asbuilt.core.testing import wait_port

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = Proc([sys.executable, "-m", "asbuilt.core.router", "--listen", endpoint], dict(os.environ), tmp / "router.log")
    wait_port(port)
    return proc, endpoint


def orchestrator_double_args(state: Path, steps: int = 3, step_s: float = 0.2, flagged: int = 1) -> list[str]:
    """Command line of the orchestrator test double."""
    return [sys.executable, str(HERE / "orchestrator_double.py"), "--state", str(state), "--steps", str(steps),
            "--step-s", str(step_s), "--flagged", str(flagged)]


class Stack:
    """Router + gateway + orchestrator test double, for one test module."""

    def __init__(self, tmp: Path, steps: int = 3, step_s: float = 0.2, **extra_env: str) -> None:
        self.tmp = tmp
        self.router, self.endpoint = start_router(tmp)
        env = {**os.environ, "ASBUILT_ZENOH_CONNECT": self.endpoint}
        self.orchestrator = Proc(orchestrator_double_args(tmp / "orch", steps, step_s), env, tmp / "orch.log")
        self.port = free_port()
        self.gateway = GatewayProc(gateway_env(self.endpoint, tmp / "data", self.port, **extra_env), tmp / "gateway.log", self.port)
        self.gateway.wait_live()
        self.url = self.gateway.url
        self.client = httpx.Client(base_url=self.url, timeout=10)

    def close(self) -> None:
        self.client.close()
        for p in (self.gateway, self.orchestrator, self.router):
            p.stop()


@pytest.fixture(scope="session")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """One router, gateway and orchestrator double shared by the API test modules."""
    s = Stack(tmp_path_factory.mktemp("stack"))
    yield s
    s.close()
