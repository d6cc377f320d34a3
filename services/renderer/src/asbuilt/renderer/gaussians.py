"""Render-ready Gaussians (torch tensors) and the backend-neutral `Frame` a renderer returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from asbuilt.core.errors import InputError


@dataclass(frozen=True, eq=False)
class Gaussians:
    """N activated 3D Gaussians on one torch device, float32.

    means (N, 3) scene units; quats (N, 4) unit w, x, y, z; scales (N, 3) standard deviations;
    opacities (N,) in [0, 1]; sh (N, K, 3) spherical-harmonic coefficients, K = (sh_degree + 1) ** 2."""

    means: torch.Tensor
    quats: torch.Tensor
    scales: torch.Tensor
    opacities: torch.Tensor
    sh: torch.Tensor
    sh_degree: int

    def __len__(self) -> int:
        return int(self.means.shape[0])

    @classmethod
    def from_arrays(
        cls,
        means: np.ndarray,
        quats: np.ndarray,
        scales: np.ndarray,
        opacities: np.ndarray,
        sh: np.ndarray,
        sh_degree: int,
        device: str | torch.device = "cpu",
    ) -> "Gaussians":
        """Build from numpy arrays (shapes as in the class docstring); quaternions are normalised here."""
        n = int(np.asarray(means).shape[0])
        k = (sh_degree + 1) ** 2
        expected = {"means": (n, 3), "quats": (n, 4), "scales": (n, 3), "opacities": (n,), "sh": (n, k, 3)}
        arrays = {"means": means, "quats": quats, "scales": scales, "opacities": opacities, "sh": sh}
        tensors = {}
        for name, arr in arrays.items():
            a = np.asarray(arr, dtype=np.float32)
            if a.shape != expected[name]:
                raise InputError(f"Gaussians.{name} has shape {a.shape}, expected {expected[name]}")
            if not np.isfinite(a).all():
                raise InputError(f"Gaussians.{name} holds NaN or inf values")
            tensors[name] = torch.from_numpy(np.ascontiguousarray(a)).to(device)
        q = tensors["quats"]
        norm = q.norm(dim=-1, keepdim=True)
        if n and bool((norm < 1e-12).any()):
            raise InputError("Gaussians.quats has a zero-length quaternion")
        tensors["quats"] = q / norm
        return cls(sh_degree=int(sh_degree), **tensors)

    @classmethod
    def from_splat(cls, splat: object, device: str | torch.device = "cpu") -> "Gaussians":
        """Build from an `asbuilt.core.scene.Splat` (or anything with the same array attributes)."""
        return cls.from_arrays(
            splat.means, splat.quats, splat.scales, splat.opacities, splat.sh, splat.sh_degree, device=device  # type: ignore[attr-defined]
        )


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered view, numpy arrays on the host.

    rgb (H, W, 3) float32 linear values as composited (background included, not clipped);
    depth_m (H, W) float32 expected depth along the optical axis, sum(w_i z_i) / alpha, 0 where alpha == 0;
    alpha (H, W) float32 = 1 - final transmittance;
    attributes (H, W, C) float32 = sum(w_i a_i), not normalised by alpha, or None;
    max_weight_id (H, W) int32 index of the Gaussian with the largest weight w_i = alpha_i T_i, -1 where none,
    or None when not asked for."""

    rgb: np.ndarray
    depth_m: np.ndarray
    alpha: np.ndarray
    attributes: np.ndarray | None = None
    max_weight_id: np.ndarray | None = None

    def rgb_uint8(self) -> np.ndarray:
        """(H, W, 3) uint8: the composited values times 255, rounded and clipped (no tone mapping)."""
        return np.clip(np.rint(self.rgb * 255.0), 0, 255).astype(np.uint8)
