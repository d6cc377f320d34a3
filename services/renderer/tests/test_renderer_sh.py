"""View-dependent colour: the 3DGS SH basis (degrees 1-3) against scipy's complex spherical harmonics."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.special import sph_harm_y

from asbuilt.core.cameras import look_at
from asbuilt.renderer import torch_cpu
from asbuilt.renderer.gaussians import Gaussians


def _real_sh_3dgs(deg: int, m: int, d: np.ndarray) -> np.ndarray:
    """3DGS's real SH: Condon-Shortley phase kept, sqrt(2) Im Y_l^|m| for m < 0, sqrt(2) Re Y_l^m for m > 0."""
    theta = np.arccos(np.clip(d[:, 2], -1, 1))
    phi = np.arctan2(d[:, 1], d[:, 0])
    if m == 0:
        return sph_harm_y(deg, 0, theta, phi).real
    y = sph_harm_y(deg, abs(m), theta, phi)
    return np.sqrt(2) * (y.imag if m < 0 else y.real)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_sh_basis_matches_direct_evaluation(degree):
    rng = np.random.default_rng(degree)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    basis = torch_cpu.sh_basis(torch.from_numpy(d), degree).numpy()
    k = 0
    for deg in range(degree + 1):
        for m in range(-deg, deg + 1):
            np.testing.assert_allclose(basis[:, k], _real_sh_3dgs(deg, m, d), atol=1e-10, err_msg=f"l={deg} m={m}")
            k += 1
    assert basis.shape[1] == (degree + 1) ** 2


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_rendered_colour_depends_on_view(degree):
    rng = np.random.default_rng(10 + degree)
    k = (degree + 1) ** 2
    sh = rng.normal(0, 0.4, (1, k, 3)).astype(np.float32)
    sh[0, 0] = 0.2
    centre = np.array([0.3, -0.2, 0.5])
    g = Gaussians.from_arrays(centre[None], np.array([[1, 0, 0, 0]]), np.full((1, 3), 0.05), np.array([0.6]), sh,
                              degree)
    seen = []
    for eye in [(0.3, -0.2, 3.0), (2.5, 1.0, 0.5), (-1.0, -2.5, -1.0)]:
        eye = np.asarray(eye)
        cam = look_at(eye, centre, (0, 0, 1), 33, 33, 20.0)
        frame = torch_cpu.render(g, cam)
        d = (centre - eye) / np.linalg.norm(centre - eye)
        colour = np.zeros(3)
        i = 0
        for deg in range(degree + 1):
            for m in range(-deg, deg + 1):
                colour += _real_sh_3dgs(deg, m, d[None])[0] * sh[0, i].astype(np.float64)
                i += 1
        colour = np.maximum(colour + 0.5, 0.0)
        # The centre projects onto the centre of pixel (16, 16): alpha there is the opacity.
        np.testing.assert_allclose(frame.alpha[16, 16], 0.6, atol=1e-5)
        np.testing.assert_allclose(frame.rgb[16, 16], 0.6 * colour, atol=2e-5)
        seen.append(frame.rgb[16, 16])
    assert np.ptp(np.array(seen), axis=0).max() > 0.01


def test_negative_colour_is_clamped_at_zero():
    sh = np.zeros((1, 1, 3), np.float32)
    sh[0, 0] = (-0.4 - 0.5) / torch_cpu.SH_C0
    colour = torch_cpu.sh_to_rgb(torch.from_numpy(sh), torch.tensor([[0.0, 0.0, 1.0]]), 0)
    assert colour.tolist() == [[0.0, 0.0, 0.0]]
