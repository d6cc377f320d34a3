"""Bus across real OS processes: request/reply, typed errors, deadlines, liveliness, start-up failure."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from asbuilt.core.bus import Bus
from asbuilt.core.errors import BusUnavailable, DeadlineExceeded, InputError, NoResponder, RemoteError
from asbuilt.core.keys import HEALTH
from asbuilt.core.messages.jobs import Empty
from asbuilt.core.settings import BusSettings

PEER = Path(__file__).with_name("bus_peer.py")
sys.path.insert(0, str(PEER.parent))
from bus_peer import ECHO, Ping  # noqa: E402


def _wait(pred, timeout_s=15.0, step=0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(step)
    return pred()


@pytest.fixture
def peer(zenoh_router):
    proc = subprocess.Popen([sys.executable, str(PEER), "testpeer"], env=dict(os.environ), stderr=subprocess.PIPE)
    bus = Bus("tester")
    assert _wait(lambda: bus.alive("testpeer").get("testpeer")), "peer never declared its liveliness token"
    yield proc, bus
    bus.close()
    if proc.poll() is None:
        proc.terminate()
        proc.wait(10)


def test_request_reply_across_processes(peer):
    proc, bus = peer
    arr = np.arange(12, dtype=np.float32).reshape(3, 4)
    pong = bus.request(ECHO, Ping(text="hello", array=arr), timeout_s=10)
    assert pong.text == "HELLO"
    assert pong.pid == proc.pid
    np.testing.assert_array_equal(pong.array, arr * 2)
    health = bus.request(HEALTH.at(service="testpeer"), Empty(), timeout_s=5)
    assert health.service == "testpeer" and health.status == "ok"


def test_typed_error_replies(peer):
    _, bus = peer
    with pytest.raises(InputError, match="you asked"):
        bus.request(ECHO, Ping(fail="input"), timeout_s=10)
    with pytest.raises(RemoteError, match="boom") as info:
        bus.request(ECHO, Ping(fail="crash"), timeout_s=10)
    assert info.value.code == "internal"


def test_deadline_expiry(peer):
    _, bus = peer
    start = time.monotonic()
    with pytest.raises(DeadlineExceeded):
        bus.request(ECHO, Ping(sleep_s=3), timeout_s=0.5)
    assert time.monotonic() - start < 2.5


def test_no_responder(zenoh_router):
    with Bus("tester") as bus:
        with pytest.raises(NoResponder):
            bus.request(ECHO, Ping(), timeout_s=3)


def test_liveliness_appears_and_disappears_on_kill(zenoh_router):
    seen: list[tuple[str, str, bool]] = []
    with Bus("watcher") as bus:
        bus.watch_liveliness(lambda s, i, alive: seen.append((s, i, alive)), service="testpeer")
        proc = subprocess.Popen([sys.executable, str(PEER), "testpeer"], env=dict(os.environ), stderr=subprocess.DEVNULL)
        try:
            assert _wait(lambda: any(alive for _, _, alive in seen))
            instance = next(i for _, i, alive in seen if alive)
            proc.send_signal(signal.SIGKILL)
            proc.wait(5)
            t0 = time.monotonic()
            assert _wait(lambda: (instance, False) in [(i, a) for _, i, a in seen], timeout_s=15)
            assert time.monotonic() - t0 < 15
            assert "testpeer" not in bus.alive("testpeer")
        finally:
            if proc.poll() is None:
                proc.kill()


def test_clean_shutdown_on_sigterm(zenoh_router):
    proc = subprocess.Popen([sys.executable, str(PEER), "testpeer"], env=dict(os.environ), stderr=subprocess.PIPE)
    with Bus("watcher") as bus:
        assert _wait(lambda: bus.alive("testpeer").get("testpeer"))
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
        assert _wait(lambda: not bus.alive("testpeer").get("testpeer"), timeout_s=5)


def test_start_without_router_fails_fast_with_advice():
    settings = BusSettings(zenoh_connect=["tcp/127.0.0.1:9"], connect_timeout_s=1.0)
    start = time.monotonic()
    with pytest.raises(BusUnavailable, match="ASBUILT_ZENOH_CONNECT"):
        Bus("lonely", settings)
    assert time.monotonic() - start < 5


def test_service_process_exits_2_without_router():
    env = {**os.environ, "ASBUILT_ZENOH_CONNECT": "tcp/127.0.0.1:9", "ASBUILT_CONNECT_TIMEOUT_S": "1"}
    res = subprocess.run([sys.executable, str(PEER)], env=env, capture_output=True, text=True, timeout=30)
    assert res.returncode == 2
    assert "cannot reach the zenoh router" in res.stderr
