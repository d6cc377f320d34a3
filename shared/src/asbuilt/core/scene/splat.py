"""3D Gaussian Splatting scenes: the `Splat` arrays and the INRIA PLY reader / writer."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from asbuilt.core.errors import DataError

from . import _ply
from ._atomic import write_bytes_atomic

SH_C0 = 0.28209479177387814
"""Zeroth real spherical-harmonic constant: colour = 0.5 + SH_C0 * f_dc."""

_REST_TO_DEGREE = {0: 0, 9: 1, 24: 2, 45: 3}
_REQUIRED = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
_MIN_QUAT_NORM = 1e-12


@dataclass(frozen=True, eq=False)
class Splat:
    """Activated Gaussians of a 3DGS scene, N Gaussians, scene units.

    means (N, 3) float32 centres; quats (N, 4) float32 unit quaternions w, x, y, z;
    scales (N, 3) float32 standard deviations (exp of the stored log scale);
    opacities (N,) float32 in [0, 1] (sigmoid of the stored logit);
    sh (N, K, 3) float32 spherical-harmonic coefficients, K = (sh_degree + 1) ** 2, sh[:, 0] is f_dc;
    dropped: counts of Gaussians removed at load time by reason (empty unless read with on_invalid="drop").
    """

    means: np.ndarray
    quats: np.ndarray
    scales: np.ndarray
    opacities: np.ndarray
    sh: np.ndarray
    sh_degree: int
    dropped: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.means.shape[0]
        k = (self.sh_degree + 1) ** 2
        shapes = {"means": (n, 3), "quats": (n, 4), "scales": (n, 3), "opacities": (n,), "sh": (n, k, 3)}
        for name, shape in shapes.items():
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"Splat.{name} has shape {arr.shape}, expected {shape}")

    def __len__(self) -> int:
        return int(self.means.shape[0])

    @property
    def colours(self) -> np.ndarray:
        """(N, 3) float32 view-independent RGB in [0, 1] from the DC term (clipped)."""
        return np.clip(0.5 + SH_C0 * self.sh[:, 0, :], 0.0, 1.0).astype(np.float32)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return (1.0 / (1.0 + np.exp(-x.astype(np.float64)))).astype(np.float32)


def splat_header(path: Path):
    """Parse and check a 3DGS PLY header: (header, vertex element, property names, f_rest count)."""
    header = _ply.read_header(path)
    el = header.element("vertex")
    if el is None:
        raise DataError(path, "PLY has no 'vertex' element")
    names = set(el.names())
    missing = [p for p in _REQUIRED if p not in names]
    if missing:
        raise DataError(path, f"not a 3DGS PLY: missing properties {', '.join(missing)}")
    n_rest = sum(1 for p in names if p.startswith("f_rest_"))
    if n_rest not in _REST_TO_DEGREE:
        raise DataError(path, f"{n_rest} f_rest_* properties; expected 0, 9, 24 or 45 (SH degree 0-3)")
    return header, el, names, n_rest


def read_splat(path: str | os.PathLike, *, on_invalid: Literal["raise", "drop"] = "raise") -> Splat:
    """Read an INRIA 3DGS PLY (binary little/big endian or ASCII; SH degree 0-3 from the f_rest count;
    extra properties ignored). Gaussians with non-finite values or zero-length quaternions raise DataError
    (on_invalid="raise") or are removed and counted in `Splat.dropped` (on_invalid="drop")."""
    path = Path(path)
    header, el, names, n_rest = splat_header(path)
    rest_names = [f"f_rest_{i}" for i in range(n_rest)]
    absent = [p for p in rest_names if p not in names]
    if absent:
        raise DataError(path, f"f_rest_* properties are not numbered 0..{n_rest - 1}: missing {absent[0]}")
    if el.count == 0:
        raise DataError(path, "splat has zero Gaussians")
    degree = _REST_TO_DEGREE[n_rest]
    v = _ply.read_element(path, header, "vertex")
    n = el.count

    def cols(keys: list[str]) -> np.ndarray:
        return np.stack([v[k].astype(np.float32) for k in keys], axis=1) if keys else np.zeros((n, 0), np.float32)

    means = cols(["x", "y", "z"])
    raw_quats = cols(["rot_0", "rot_1", "rot_2", "rot_3"])
    log_scales = cols(["scale_0", "scale_1", "scale_2"])
    logit = v["opacity"].astype(np.float32)
    dc = cols(["f_dc_0", "f_dc_1", "f_dc_2"])
    rest = cols(rest_names)
    k = (degree + 1) ** 2
    sh = np.empty((n, k, 3), np.float32)
    sh[:, 0, :] = dc
    if k > 1:
        sh[:, 1:, :] = rest.reshape(n, 3, k - 1).transpose(0, 2, 1)

    finite = (np.isfinite(means).all(1) & np.isfinite(raw_quats).all(1) & np.isfinite(log_scales).all(1)
              & np.isfinite(logit) & np.isfinite(sh).all((1, 2)))
    qnorm = np.linalg.norm(raw_quats.astype(np.float64), axis=1)
    zero_q = finite & (qnorm < _MIN_QUAT_NORM)
    with np.errstate(over="ignore"):
        scales = np.exp(log_scales.astype(np.float64)).astype(np.float32)
    overflow = finite & ~np.isfinite(scales).all(1)
    bad = {"non_finite": int((~finite).sum()), "zero_quaternion": int(zero_q.sum()),
           "scale_overflow": int(overflow.sum())}
    keep = finite & ~zero_q & ~overflow
    if not keep.all():
        first = int(np.flatnonzero(~keep)[0])
        summary = ", ".join(f"{c} {k_.replace('_', ' ')}" for k_, c in bad.items() if c)
        if on_invalid == "raise":
            raise DataError(path, f"invalid Gaussians: {summary} (first at index {first})",
                            detail={"counts": {k_: c for k_, c in bad.items() if c}, "first_index": first})
        if not keep.any():
            raise DataError(path, f"no valid Gaussians left: {summary}")
    dropped = {k_: c for k_, c in bad.items() if c}
    quats = (raw_quats[keep] / qnorm[keep, None]).astype(np.float32)
    return Splat(means=np.ascontiguousarray(means[keep]), quats=quats, scales=np.ascontiguousarray(scales[keep]),
                 opacities=_sigmoid(logit[keep]), sh=np.ascontiguousarray(sh[keep]), sh_degree=degree,
                 dropped=dropped)


def write_splat(path: str | os.PathLike, splat: Splat) -> None:
    """Write `splat` atomically as a binary little-endian INRIA 3DGS PLY (normals zero, log scales,
    opacity logits, f_rest channel-major)."""
    n = len(splat)
    k = (splat.sh_degree + 1) ** 2
    fields = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    fields += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    fields += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    out = np.zeros(n, dtype=[(f, "<f4") for f in fields])
    for i, c in enumerate("xyz"):
        out[c] = splat.means[:, i]
    for i in range(3):
        out[f"f_dc_{i}"] = splat.sh[:, 0, i]
    if k > 1:
        rest = splat.sh[:, 1:, :].transpose(0, 2, 1).reshape(n, 3 * (k - 1))
        for i in range(3 * (k - 1)):
            out[f"f_rest_{i}"] = rest[:, i]
    eps = 1e-7
    op = np.clip(splat.opacities.astype(np.float64), eps, 1.0 - eps)
    out["opacity"] = np.log(op / (1.0 - op))
    log_s = np.log(np.maximum(splat.scales.astype(np.float64), 1e-30))
    for i in range(3):
        out[f"scale_{i}"] = log_s[:, i]
        out[f"rot_{i}"] = splat.quats[:, i]
    out["rot_3"] = splat.quats[:, 3]
    head, body = _ply.ply_bytes(out)
    write_bytes_atomic(path, head, body)
