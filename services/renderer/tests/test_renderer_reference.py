"""torch_cpu against the brute-force per-pixel reference: real capture and random Gaussian sets."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.renderer import reference, torch_cpu
from asbuilt.renderer.gaussians import Gaussians


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(((a.astype(np.float64) - b) ** 2).mean())
    return np.inf if mse == 0 else 10 * np.log10(1.0 / mse)


def _compare(arrays: dict, cam, attributes=None):
    g = Gaussians.from_arrays(**arrays)
    fast = torch_cpu.render(g, cam, attributes=None if attributes is None else __import__("torch").from_numpy(attributes))
    ref = reference.render_reference(camera=cam, attributes=attributes, **arrays)
    return fast, ref


def test_real_splat_matches_reference(fruit, fruit_camera_factory):
    cam = fruit_camera_factory(64, 48)
    arrays = dict(means=fruit.means, quats=fruit.quats, scales=fruit.scales, opacities=fruit.opacities,
                  sh=fruit.sh, sh_degree=fruit.sh_degree)
    fast, ref = _compare(arrays, cam)
    assert (ref.alpha > 0.5).mean() > 0.3
    assert _psnr(np.clip(fast.rgb, 0, 1), np.clip(ref.rgb, 0, 1)) >= 40.0
    m = ref.alpha > 0.5
    np.testing.assert_allclose(fast.depth_m[m], ref.depth_m[m], rtol=0.01)
    np.testing.assert_allclose(fast.alpha, ref.alpha, atol=1e-3)
    assert (fast.max_weight_id == ref.max_weight_id).mean() > 0.99


@pytest.mark.parametrize("seed,degree", [(1, 0), (2, 1), (3, 3)])
def test_random_sets_match_reference(seed, degree, make_gaussians, make_camera):
    arrays = make_gaussians(150, seed, sh_degree=degree)
    # Some Gaussians behind the camera, some close to it, one huge: culling and big footprints are exercised.
    arrays["means"][:10, 2] *= -1
    arrays["means"][10:13, 2] = 0.05
    arrays["scales"][13] = 1.5
    cam = make_camera(40, 32, f=30.0, background=(0.2, 0.3, 0.4))
    attrs = np.random.default_rng(seed).normal(size=(150, 2)).astype(np.float32)
    fast, ref = _compare(arrays, cam, attrs)
    assert _psnr(fast.rgb, ref.rgb) >= 40.0
    m = ref.alpha > 0.5
    assert m.any()
    np.testing.assert_allclose(fast.depth_m[m], ref.depth_m[m], rtol=0.01)
    np.testing.assert_allclose(fast.attributes, ref.attributes, atol=1e-3)
    assert (fast.max_weight_id == ref.max_weight_id).mean() > 0.98


def test_real_splat_text_is_visible(fruit, fruit_camera_factory):
    frame = torch_cpu.render(Gaussians.from_splat(fruit), fruit_camera_factory(160, 120), want_ids=False)
    assert (frame.alpha > 0.5).mean() > 0.4
    lum = frame.rgb_uint8().astype(np.float64) @ [0.299, 0.587, 0.114] / 255.0
    band = lum[:, 30:130]
    dark = (band < 0.45).mean(axis=1)
    bright = (band > 0.7).mean(axis=1)
    # The lid: a bright field with two lines of dark letters ("MIXED" over "DROPS") and a clean gap between.
    gap = 45 + int(np.argmin(dark[45:70]))
    assert dark[gap] < 0.02 and bright[gap] > 0.8
    above, below = dark[gap - 25 : gap], dark[gap + 1 : gap + 26]
    assert (above > 0.08).sum() >= 10 and (below > 0.08).sum() >= 10
    assert bright[gap - 25 : gap + 26].mean() > 0.5


def test_chunk_size_and_workers_do_not_change_pixels(fruit, fruit_camera_factory):
    g = Gaussians.from_splat(fruit)
    cam = fruit_camera_factory(96, 64)
    a = torch_cpu.render(g, cam, chunk=7)
    b = torch_cpu.render(g, cam, chunk=64)
    c = torch_cpu.render(g, cam, chunk=64, workers=3)
    np.testing.assert_array_equal(c.rgb, b.rgb)
    np.testing.assert_array_equal(c.max_weight_id, b.max_weight_id)
    np.testing.assert_allclose(a.rgb, b.rgb, atol=1e-5)
    np.testing.assert_allclose(a.alpha, b.alpha, atol=1e-5)
    assert (a.max_weight_id == b.max_weight_id).mean() > 0.999
