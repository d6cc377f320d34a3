"""Fixtures for the reasoner tests: a real zenoh router and makers of noisy constructed geometry."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from asbuilt.core.messages.camera import Camera
from asbuilt.core.messages.reasoner import InstanceInput, InstanceView
from asbuilt.core.testing import zenoh_router  # noqa: F401


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = _unit(np.cross(a, h))
    return e1, np.cross(a, e1)


def pipe_points(rng, start, end, radius, n=600, arc=2 * np.pi, noise=0.001) -> np.ndarray:
    """(n, 3) points on the surface of the cylinder start→end (an `arc` of its circumference) with noise."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    a = _unit(end - start)
    e1, e2 = _basis(a)
    t = rng.uniform(0, np.linalg.norm(end - start), n)
    th = rng.uniform(0, arc, n)
    pts = start + np.outer(t, a) + radius * (np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2))
    return pts + rng.normal(0, noise, pts.shape)


def rect_points(rng, center, u, v, half_u, half_v, n=1500, noise=0.003) -> np.ndarray:
    """(n, 3) points on a rectangle centred at `center` spanned by unit u, v with half sizes, with normal noise."""
    u, v = _unit(u), _unit(v)
    nrm = np.cross(u, v)
    s = rng.uniform(-1, 1, (n, 2)) * [half_u, half_v]
    pts = np.asarray(center, float) + np.outer(s[:, 0], u) + np.outer(s[:, 1], v)
    return pts + np.outer(rng.normal(0, noise, n), nrm)


def blob_points(rng, center, radius, n=200) -> np.ndarray:
    """(n, 3) points on a sphere of `radius` around `center`."""
    d = rng.normal(size=(n, 3))
    return np.asarray(center, float) + radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def instance(id, label, points, *, prob=0.95, score=0.9, views=()) -> InstanceInput:
    """An InstanceInput with confident defaults."""
    return InstanceInput(id=id, label=label, label_probability=prob, mask_score=score, points=points, views=list(views))


def look_at(position, target, *, width=640, height=480, f=500.0) -> Camera:
    """A pinhole camera at `position` looking at `target` (OpenCV axes; world z up)."""
    pos, tgt = np.asarray(position, float), np.asarray(target, float)
    z = _unit(tgt - pos)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = _unit(np.cross(z, up))
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ pos
    return Camera(width=width, height=height, K=[[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], world_to_camera=T)


def view_of(cam: Camera, view_id: int, points: np.ndarray, score: float = 0.9) -> InstanceView:
    """The InstanceView the segmenter would report for `points` seen by `cam` (bbox of the projections clipped
    to the frame; touches_border when any projection falls on or beyond an edge)."""
    q = (cam.world_to_camera_array @ np.c_[points, np.ones(len(points))].T).T
    front = q[:, 2] > 1e-6
    uv = (cam.K_array @ q[front, :3].T).T
    uv = uv[:, :2] / uv[:, 2:3]
    raw_out = (~front).any() or (uv[:, 0] < 0).any() or (uv[:, 0] >= cam.width).any() or (uv[:, 1] < 0).any() \
        or (uv[:, 1] >= cam.height).any()
    x0, y0 = np.clip(uv.min(axis=0), 0, [cam.width, cam.height]).astype(int)
    x1, y1 = np.clip(np.ceil(uv.max(axis=0)), 0, [cam.width, cam.height]).astype(int)
    return InstanceView(view_id=view_id, mask_score=score, bbox=(int(x0), int(y0), int(x1), int(y1)),
                        touches_border=bool(raw_out), pixels=int(front.sum()))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


@pytest.fixture
def geo() -> SimpleNamespace:
    """The geometry makers as one namespace."""
    return SimpleNamespace(pipe=pipe_points, rect=rect_points, blob=blob_points, instance=instance, look_at=look_at,
                           view_of=view_of)
