"""Fixtures of the renderer tests: the real zenoh router, the real splat, and small Gaussian builders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from asbuilt.core.testing import (
    DATA_DIR,
    zenoh_router,  # noqa: F401
)

DATA = DATA_DIR
FRUIT = (DATA / "supersplat_fruit_drops_3dgs" / "fruit_drops_minimal.ply").resolve()


@pytest.fixture(scope="session")
def fruit_path() -> Path:
    """The real 3DGS capture (4,721 Gaussians, SH degree 3) from the shared data folder."""
    if not FRUIT.is_file():
        pytest.fail(f"shared capture missing: {FRUIT}")
    return FRUIT


@pytest.fixture(scope="session")
def fruit(fruit_path):
    """The real splat read with asbuilt.core.scene.read_splat."""
    from asbuilt.core.scene import read_splat

    return read_splat(fruit_path)


@pytest.fixture(scope="session")
def fruit_camera_factory(fruit):
    """Cameras at the origin looking at the splat's median point (image up = world -y, as the capture)."""
    from asbuilt.core.cameras import look_at

    target = np.median(fruit.means, axis=0)

    def make(width: int, height: int, fov_deg: float = 20.0):
        return look_at((0.0, 0.0, 0.0), target, (0.0, -1.0, 0.0), width, height, fov_deg)

    return make


def _gaussian_set(n: int, seed: int, sh_degree: int = 0, depth=(1.0, 4.0), spread: float = 1.0):
    """Random Gaussians in front of an identity camera: anisotropic scales, random rotations and opacities."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(*depth, n)
    means = np.stack([rng.uniform(-spread, spread, n) * z * 0.5, rng.uniform(-spread, spread, n) * z * 0.4, z], 1)
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    scales = np.exp(rng.uniform(np.log(0.01), np.log(0.3), (n, 3)))
    opac = rng.uniform(0.05, 1.0, n)
    k = (sh_degree + 1) ** 2
    sh = rng.normal(0, 0.3, (n, k, 3))
    sh[:, 0] = rng.normal(0, 1.0, (n, 3))
    return dict(means=means.astype(np.float32), quats=quats.astype(np.float32), scales=scales.astype(np.float32),
                opacities=opac.astype(np.float32), sh=sh.astype(np.float32), sh_degree=sh_degree)


def _identity_camera(width: int = 48, height: int = 40, f: float = 40.0, background=(0.0, 0.0, 0.0)):
    """A camera at the origin looking down +z (OpenCV axes), principal point at the image centre."""
    from asbuilt.core.messages import Camera

    return Camera(width=width, height=height, K=[[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]],
                  world_to_camera=np.eye(4), background=background)


@pytest.fixture
def make_gaussians():
    """Builder of random Gaussian sets (dict of arrays) in front of an identity camera."""
    return _gaussian_set


@pytest.fixture
def make_camera():
    """Builder of identity cameras (origin, looking down +z)."""
    return _identity_camera


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    """One intra-op thread: the test machine's cores are shared, and oversubscribed OpenMP threads crawl."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
