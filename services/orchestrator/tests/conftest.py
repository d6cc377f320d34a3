"""Fixtures of the orchestrator tests: a tiny constructed room (splat + scan + anchors) and the real service processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from asbuilt.core.testing import zenoh_router  # noqa: F401  (fixture)

SH_C0 = 0.28209479177387814


def _rect(origin, ea, eb, la, lb, step):
    a = np.arange(step / 2, la, step)
    b = np.arange(step / 2, lb, step)
    A, B = np.meshgrid(a, b, indexing="ij")
    return np.asarray(origin) + A.reshape(-1, 1) * np.asarray(ea) + B.reshape(-1, 1) * np.asarray(eb)


def tiny_room(step: float = 0.08) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 4 x 3 x 2.5 m room (cloud frame, metres, z up) with a door and a ceiling light:
    surface points (N, 3), colours (N, 3) uint8 and outward normals (N, 3)."""
    X, Y, Z = np.eye(3)
    parts = [
        (_rect([0, 0, 0], X, Y, 4, 3, step), (110, 110, 115), Z),          # floor
        (_rect([0, 0, 2.5], X, Y, 4, 3, step), (235, 235, 230), -Z),       # ceiling
        (_rect([0, 0, 0], X, Z, 4, 2.5, step), (200, 185, 150), Y),        # wall y = 0
        (_rect([0, 3, 0], X, Z, 4, 2.5, step), (200, 185, 150), -Y),       # wall y = 3
        (_rect([4, 0, 0], Y, Z, 3, 2.5, step), (200, 185, 150), -X),       # wall x = 4
        (_rect([0, 0, 0], Y, Z, 3, 2.5, step), (200, 185, 150), X),        # wall x = 0
        (_rect([0.02, 1.0, 0.0], Y, Z, 0.9, 2.05, step / 2), (120, 70, 30), X),    # door
        (_rect([1.7, 1.2, 2.48], X, Y, 0.6, 0.3, step / 2), (255, 250, 210), -Z),  # light
    ]
    pts, cols, nrm = [], [], []
    for p, c, n in parts:
        pts.append(p)
        cols.append(np.tile(c, (len(p), 1)))
        nrm.append(np.tile(n, (len(p), 1)))
    return np.vstack(pts), np.vstack(cols).astype(np.uint8), np.vstack(nrm)


def write_tiny_site(out: Path) -> dict:
    """splat.ply (splat frame: scale 1/1.5, rotated 30° about z, shifted), cloud.ply and anchors.json in `out`."""
    from plyfile import PlyData, PlyElement

    from asbuilt.core.scene import Splat, write_splat

    out.mkdir(parents=True, exist_ok=True)
    pts, cols, _ = tiny_room()
    ang = np.deg2rad(30.0)
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    scale, t = 1.5, np.array([2.0, -1.0, 0.3])
    splat_xyz = ((pts - t) @ R) / scale
    n = len(pts)
    sh = ((cols.astype(np.float32) / 255.0 - 0.5) / SH_C0)[:, None, :].astype(np.float32)
    splat = Splat(means=splat_xyz.astype(np.float32), quats=np.tile(np.float32([1, 0, 0, 0]), (n, 1)),
                  scales=np.full((n, 3), 0.045 / scale, np.float32), opacities=np.full(n, 0.97, np.float32),
                  sh=sh, sh_degree=0)
    write_splat(out / "splat.ply", splat)
    rng = np.random.default_rng(0)
    cloud = pts + rng.normal(0, 0.003, pts.shape)
    v = np.empty(n, dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    for i, k in enumerate("xyz"):
        v[k] = cloud[:, i]
    for i, k in enumerate(("red", "green", "blue")):
        v[k] = cols[:, i]
    PlyData([PlyElement.describe(v, "vertex")]).write(str(out / "cloud.ply"))
    corners = np.array([[0, 0, 0], [4, 0, 0], [0, 3, 0], [4, 3, 2.5], [0, 3, 2.5], [4, 0, 2.5]], float)
    anchors = {"pairs": [{"splat": (((c - t) @ R) / scale).tolist(), "cloud": c.tolist()} for c in corners]}
    (out / "anchors.json").write_text(json.dumps(anchors))
    return {"n_points": n, "scale": scale, "rotation": R, "translation": t}


@pytest.fixture
def tiny_site(tmp_path: Path) -> Path:
    """A folder with the tiny room's splat.ply, cloud.ply and anchors.json."""
    write_tiny_site(tmp_path / "site")
    return tmp_path / "site"


TINY_LOOP_ENV = {
    "ASBUILT_ORCHESTRATOR_IMAGE_WIDTH": "64",
    "ASBUILT_ORCHESTRATOR_IMAGE_HEIGHT": "48",
    "ASBUILT_ORCHESTRATOR_LOOKS_AROUND": "3",
    "ASBUILT_ORCHESTRATOR_LOOKS_UP": "0",
    "ASBUILT_ORCHESTRATOR_MAX_STATIONS": "1",
    "ASBUILT_ORCHESTRATOR_MAX_VIEWS": "5",
}


def start_service(name: str, env: dict[str, str], log_dir: Path) -> subprocess.Popen:
    """Start `python -m asbuilt.<name>` with its output in log_dir/<name>.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    log = open(log_dir / f"{name}.log", "ab")
    try:
        return subprocess.Popen([sys.executable, "-m", f"asbuilt.{name}"], env=env, stdout=log, stderr=subprocess.STDOUT)
    finally:
        log.close()


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.fixture
def backing_services(zenoh_router: str, tmp_path: Path) -> Iterator[dict[str, str]]:  # noqa: F811
    """Renderer, segmenter, VLM broker + worker and reasoner as real processes; yields the env for more."""
    env = {**os.environ, "ASBUILT_ZENOH_CONNECT": zenoh_router, "ASBUILT_DATA_DIR": str(tmp_path / "data"),
           "ASBUILT_RENDERER_THREADS": "1"}
    env.pop("ASBUILT_INSTANCE_ID", None)
    procs = [start_service(n, env, tmp_path / "logs") for n in ("renderer", "segmenter", "vlm_broker", "vlm_worker", "reasoner")]
    try:
        from asbuilt.core.bus import Bus
        from asbuilt.core.settings import BusSettings

        with Bus("test", BusSettings(zenoh_connect=[zenoh_router])) as bus:
            deadline = time.monotonic() + 60
            want = {"renderer", "segmenter", "vlm_broker", "vlm_worker", "reasoner"}
            while time.monotonic() < deadline:
                if want <= set(bus.alive()):
                    break
                dead = [p.args[-1] for p in procs if p.poll() is not None]
                if dead:
                    raise RuntimeError(f"services exited at start: {dead}; see {tmp_path / 'logs'}")
                time.sleep(0.3)
            else:
                raise RuntimeError(f"services not alive after 60 s: {want - set(bus.alive())}")
        yield env
    finally:
        for p in procs:
            stop(p)


class Processes:
    """Starts service processes for a test and stops whatever is still running at teardown."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen] = []
        self.tiny_loop_env = dict(TINY_LOOP_ENV)

    def start(self, name: str, env: dict[str, str]) -> subprocess.Popen:
        p = start_service(name, env, self.log_dir)
        self.procs.append(p)
        return p

    def close(self) -> None:
        for p in self.procs:
            stop(p)


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Processes]:
    """A `Processes` helper (logs under tmp_path/logs)."""
    p = Processes(tmp_path / "logs")
    try:
        yield p
    finally:
        p.close()
