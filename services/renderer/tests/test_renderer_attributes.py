"""Attribute channels and max-weight ids: one-hot attributes expose each Gaussian's weight per pixel."""

from __future__ import annotations

import numpy as np
import torch

from asbuilt.renderer import torch_cpu
from asbuilt.renderer.gaussians import Gaussians


def test_one_hot_attributes_are_weights_and_ids_their_argmax(make_gaussians, make_camera):
    arrays = make_gaussians(12, seed=5, depth=(1.5, 3.0), spread=0.4)
    g = Gaussians.from_arrays(**arrays)
    cam = make_camera(40, 32, f=30.0)
    one_hot = torch.eye(12)
    frame = torch_cpu.render(g, cam, attributes=one_hot)
    w = frame.attributes
    assert w.shape == (32, 40, 12)
    # The weights of a pixel sum to its alpha, and are never negative.
    np.testing.assert_allclose(w.sum(axis=2), frame.alpha, atol=1e-5)
    assert (w >= 0).all()
    # Expected depth is the weight-averaged centre depth.
    z = arrays["means"][:, 2]
    covered = frame.alpha > 1e-3
    np.testing.assert_allclose(frame.depth_m[covered], (w @ z)[covered] / frame.alpha[covered], rtol=1e-4)
    # max_weight_id is the argmax of the weights (ties aside), -1 where nothing contributes.
    top = np.sort(w, axis=2)
    clear = covered & (top[..., -1] - top[..., -2] > 1e-5)
    assert clear.sum() > 100
    np.testing.assert_array_equal(frame.max_weight_id[clear], np.argmax(w, axis=2)[clear])
    assert (frame.max_weight_id[frame.alpha == 0] == -1).all()
    assert frame.max_weight_id.dtype == np.int32


def test_attributes_composite_like_colour(make_gaussians, make_camera):
    arrays = make_gaussians(40, seed=8)
    g = Gaussians.from_arrays(**arrays)
    cam = make_camera(32, 24, f=25.0)
    # Using each Gaussian's own view colour as its attribute reproduces the rgb image (black background).
    proj, _ = torch_cpu.project(g, cam)
    colours = torch.zeros(40, 3)
    colours[proj.ids] = torch_cpu.view_colours(g, proj.ids, cam)
    frame = torch_cpu.render(g, cam, attributes=colours)
    np.testing.assert_allclose(frame.attributes, frame.rgb, atol=1e-5)
    # Scaling attributes scales the result: composited linearly, no normalisation.
    doubled = torch_cpu.render(g, cam, attributes=2 * colours)
    np.testing.assert_allclose(doubled.attributes, 2 * frame.attributes, atol=1e-5)


def test_ids_can_be_skipped(make_gaussians, make_camera):
    g = Gaussians.from_arrays(**make_gaussians(10, seed=1))
    frame = torch_cpu.render(g, make_camera(16, 16), want_ids=False)
    assert frame.max_weight_id is None and frame.attributes is None
