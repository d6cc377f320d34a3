"""Starts and supervises the whole stack on this machine: a zenoh router and one process per service."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from asbuilt.core.errors import AsbuiltError
from asbuilt.core.keys import SERVICES
from asbuilt.core.lifetime import SUPERVISOR_ENV

BACKOFF_START_S = 0.5
STARTUP_FAILURE_CODE = 2
"""Exit code of a service that refuses to start (bad settings, missing backend): on the first start, not restarted."""
BACKOFF_MAX_S = 30.0
HEALTHY_AFTER_S = 30.0


@dataclass
class Managed:
    """One supervised child process with a restart policy (exponential back-off, reset once healthy)."""

    name: str
    argv: list[str]
    env: dict[str, str]
    log_path: Path
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = BACKOFF_START_S
    next_start: float = 0.0
    history: list[dict] = field(default_factory=list)
    fatal: str = ""

    def start(self) -> None:
        """Spawn the process, appending its output to its log file."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(self.argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        self.started_at = time.monotonic()

    @property
    def pid(self) -> int | None:
        """The running process id, or None."""
        return self.proc.pid if self.proc is not None and self.proc.poll() is None else None


class Stack:
    """Router + every service on loopback, supervised; use as a context manager or start()/stop()."""

    def __init__(
        self,
        *,
        vlm_workers: int = 1,
        gateway_host: str = "127.0.0.1",
        gateway_port: int = 8080,
        router_port: int = 7447,
        data_dir: str | os.PathLike | None = None,
        env: dict[str, str] | None = None,
        on_event: Callable[[str], None] | None = None,
        ready_timeout_s: float = 90.0,
    ) -> None:
        if vlm_workers < 1:
            raise AsbuiltError("--vlm-workers must be at least 1")
        self.vlm_workers = vlm_workers
        self.gateway_host = gateway_host
        self.gateway_port = gateway_port
        self.router_endpoint = f"tcp/127.0.0.1:{router_port}"
        self.router_port = router_port
        self.data_dir = Path(data_dir or os.environ.get("ASBUILT_DATA_DIR", ".asbuilt")).resolve()
        self.extra_env = env or {}
        self.on_event = on_event or (lambda msg: sys.stderr.write(f"asbuilt up: {msg}\n"))
        self.ready_timeout_s = ready_timeout_s
        self.processes: list[Managed] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._monitor: threading.Thread | None = None

    @property
    def gateway_url(self) -> str:
        """Base URL of the gateway."""
        return f"http://{self.gateway_host}:{self.gateway_port}"

    def _env(self, instance: str) -> dict[str, str]:
        env = {
            **os.environ,
            "ASBUILT_ZENOH_CONNECT": self.router_endpoint,
            "ASBUILT_DATA_DIR": str(self.data_dir),
            "ASBUILT_GATEWAY_HOST": self.gateway_host,
            "ASBUILT_GATEWAY_PORT": str(self.gateway_port),
            "PYTHONUNBUFFERED": "1",
            **self.extra_env,
            SUPERVISOR_ENV: str(os.getpid()),
        }
        env.pop("ASBUILT_INSTANCE_ID", None)
        return env

    def _plan(self) -> list[Managed]:
        logs = self.data_dir / "logs"
        out = [
            Managed(
                "router",
                [sys.executable, "-m", "asbuilt.core.router", "--listen", self.router_endpoint],
                self._env("router"),
                logs / "router.log",
            )
        ]
        for service in SERVICES:
            count = self.vlm_workers if service == "vlm_worker" else 1
            for i in range(count):
                name = service if count == 1 else f"{service}.{i + 1}"
                out.append(Managed(name, [sys.executable, "-m", f"asbuilt.{service}"], self._env(name), logs / f"{name}.log"))
        return out

    def start(self) -> "Stack":
        """Start the router, then every service; returns once all processes are spawned."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.processes = self._plan()
        router, services = self.processes[0], self.processes[1:]
        router.start()
        _wait_port(self.router_port, 15.0, router)
        for m in services:
            m.start()
        self.on_event(f"started router on {self.router_endpoint} and {len(services)} service processes; logs in {self.data_dir / 'logs'}")
        self._monitor = threading.Thread(target=self._supervise, name="asbuilt-supervisor", daemon=True)
        self._monitor.start()
        return self

    def _supervise(self) -> None:
        while not self._stop.wait(0.2):
            now = time.monotonic()
            with self._lock:
                for m in self.processes:
                    if m.fatal:
                        continue
                    if m.proc is None:
                        if now >= m.next_start:
                            m.start()
                            self.on_event(f"restarted {m.name} (restart #{m.restarts}, pid {m.proc.pid})")
                        continue
                    code = m.proc.poll()
                    if code is None:
                        if now - m.started_at > HEALTHY_AFTER_S:
                            m.backoff_s = BACKOFF_START_S
                        continue
                    m.history.append({"exit_code": code, "ran_s": round(now - m.started_at, 1)})
                    if code == STARTUP_FAILURE_CODE and m.restarts == 0:
                        m.fatal = _last_lines(m.log_path)
                        self.on_event(f"{m.name} refused to start (exit code 2), not restarting: {m.fatal}")
                        continue
                    m.proc = None
                    m.restarts += 1
                    m.next_start = now + m.backoff_s
                    self.on_event(f"{m.name} exited with code {code}; restarting in {m.backoff_s:.1f} s (log: {m.log_path})")
                    m.backoff_s = min(m.backoff_s * 2, BACKOFF_MAX_S)

    def readiness(self) -> dict | None:
        """The gateway's /readyz body, or None when it does not answer."""
        try:
            with urllib.request.urlopen(self.gateway_url + "/readyz", timeout=2) as resp:
                return json.loads(resp.read())
        except (urllib.error.URLError, OSError, ValueError):
            return None

    def wait_ready(self, timeout_s: float | None = None) -> dict:
        """Block until /readyz says ready (every service has an instance); raise with the missing ones."""
        deadline = time.monotonic() + (timeout_s or self.ready_timeout_s)
        body: dict | None = None
        while time.monotonic() < deadline:
            fatal = [m for m in self.processes if m.fatal]
            if fatal:
                raise AsbuiltError("; ".join(f"{m.name} cannot start: {m.fatal} (log: {m.log_path})" for m in fatal))
            body = self.readiness()
            if body and body.get("ready"):
                return body
            time.sleep(0.5)
        missing = [s for s in SERVICES if not (body or {}).get("services", {}).get(s, {}).get("instances")]
        raise AsbuiltError(
            f"stack not ready after {timeout_s or self.ready_timeout_s:g} s; missing: {', '.join(missing) or 'gateway'}; "
            f"see the logs in {self.data_dir / 'logs'}"
        )

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every service, then the router; SIGKILL what is left after `timeout_s`."""
        self._stop.set()
        if self._monitor is not None:
            self._monitor.join(2)
        with self._lock:
            ordered = self.processes[1:] + self.processes[:1]
            for m in ordered[:-1]:
                _signal(m, signal.SIGTERM)
            deadline = time.monotonic() + timeout_s
            for m in ordered[:-1]:
                _reap(m, deadline)
            if ordered:
                _signal(ordered[-1], signal.SIGTERM)
                _reap(ordered[-1], time.monotonic() + 5)

    def __enter__(self) -> "Stack":
        self.start()
        try:
            self.wait_ready()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _signal(m: Managed, sig: int) -> None:
    if m.proc is not None and m.proc.poll() is None:
        try:
            m.proc.send_signal(sig)
        except ProcessLookupError:
            pass


def _reap(m: Managed, deadline: float) -> None:
    if m.proc is None:
        return
    try:
        m.proc.wait(max(0.1, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        m.proc.kill()
        m.proc.wait(5)


def _last_lines(path: Path, n: int = 3) -> str:
    """The last non-empty lines of a log file, joined, for a one-line message."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    return " | ".join(lines[-n:])[-400:]


def _wait_port(port: int, timeout_s: float, m: Managed) -> None:
    import socket

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if m.proc is not None and m.proc.poll() is not None:
            raise AsbuiltError(f"the zenoh router exited at start (code {m.proc.returncode}); is port {port} in use? see {m.log_path}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AsbuiltError(f"the zenoh router did not listen on port {port} within {timeout_s:g} s; see {m.log_path}")
