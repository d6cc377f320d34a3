"""`asbuilt up` end to end: every service listed by /readyz, a killed instance replaced, clean stop."""

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

from asbuilt.core.keys import SERVICES
from asbuilt.core.testing import free_port


def _readyz(port: int) -> dict | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=2) as resp:
            return json.loads(resp.read())
    except Exception:
        return None


def _until(pred, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.25)
    return None


@pytest.fixture
def stack(tmp_path):
    port, router = free_port(), free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "asbuilt.cli.main", "up", "--vlm-workers", "2", "--port", str(port),
         "--router-port", str(router), "--data-dir", str(tmp_path / "data")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
    )
    yield proc, port
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_up_readiness_and_restart(stack):
    proc, port = stack
    t0 = time.monotonic()
    body = _until(lambda: (b := _readyz(port)) and b.get("ready") and b, 60)
    assert body, f"not ready within 60 s: {_readyz(port)}"
    assert time.monotonic() - t0 < 60
    for name in SERVICES:
        assert body["services"][name]["instances"], name
    assert len(body["services"]["vlm_worker"]["instances"]) == 2

    victim = body["services"]["segmenter"]["instances"][0]
    pid = int(victim.split("-")[1])
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    gone = _until(lambda: (b := _readyz(port)) and victim not in b["services"].get("segmenter", {}).get("instances", []), 15)
    assert gone, "killed instance still listed after 15 s"
    back = _until(lambda: (b := _readyz(port)) and [i for i in b["services"].get("segmenter", {}).get("instances", []) if i != victim], 30)
    assert back, "no new segmenter instance within 30 s"
    assert time.monotonic() - killed < 30

    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 0
    _, err = proc.communicate(timeout=5)
    assert "restarting" in err and "segmenter" in err
    with pytest.raises(ProcessLookupError):
        os.kill(int(back[0].split("-")[1]), 0)


def test_up_stops_with_the_reason_when_a_service_refuses_to_start(tmp_path):
    env = {**os.environ, "ASBUILT_TOKENS": "short=projectA"}
    res = subprocess.run(
        [sys.executable, "-m", "asbuilt.cli.main", "up", "--port", str(free_port()), "--router-port", str(free_port()),
         "--data-dir", str(tmp_path / "data")],
        env=env, capture_output=True, text=True, timeout=120,
    )
    assert res.returncode == 1
    assert "gateway cannot start" in res.stderr and "ASBUILT_TOKENS" in res.stderr
    assert "restarted gateway" not in res.stderr
