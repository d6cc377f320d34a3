"""The `gsplat` backend (CUDA): gsplat==1.5.3's rasterisation with the same outputs as torch_cpu.

RGB, expected depth (normalised by alpha, gsplat's "ED") and alpha come from `gsplat.rasterization`;
attribute channels from a second pass with the attributes as plain colour channels. max_weight_id is not an
output of gsplat, so it comes from the torch_cpu compositor run on the same CUDA device."""

from __future__ import annotations

import numpy as np
import torch

try:
    import gsplat
except ImportError as exc:  # pragma: no cover - depends on the optional extra
    raise ImportError(f"gsplat is not installed ({exc}); install the renderer's 'gsplat' extra") from exc

from asbuilt.core.errors import BackendUnavailable
from asbuilt.core.messages import Camera

from . import torch_cpu
from .gaussians import Frame, Gaussians


class GsplatBackend:
    """CUDA rasteriser from gsplat; scenes stay resident on the GPU."""

    name = "gsplat"

    def __init__(self, device: str = "cuda", chunk: int = 64, threads: int = 0, workers: int = 1) -> None:
        if not torch.cuda.is_available():
            raise BackendUnavailable("renderer backend 'gsplat' needs a CUDA device and torch sees none")
        self.device = torch.device(device if device.startswith("cuda") else "cuda")
        self.chunk = chunk

    def prepare(self, splat: object) -> Gaussians:
        """Upload a Splat's arrays to the GPU once."""
        return Gaussians.from_splat(splat, device=self.device)

    def render(self, scene: Gaussians, camera: Camera, attributes: np.ndarray | None = None,
               want_ids: bool = True) -> Frame:
        """Render one view; attributes (N, C) float32 or None."""
        K, T = torch_cpu.camera_tensors(camera, self.device)
        bg = torch.tensor(camera.background, dtype=torch.float32, device=self.device)
        common = dict(
            means=scene.means, quats=scene.quats, scales=scene.scales, opacities=scene.opacities,
            viewmats=T[None], Ks=K[None], width=camera.width, height=camera.height,
            near_plane=torch_cpu.NEAR_PLANE, eps2d=torch_cpu.LOWPASS, packed=False,
            tile_size=torch_cpu.TILE, rasterize_mode="classic",
        )
        with torch.no_grad():
            colors, alphas, _ = gsplat.rasterization(
                colors=scene.sh, sh_degree=scene.sh_degree, backgrounds=bg[None], render_mode="RGB+ED", **common
            )
            rgb = colors[0, ..., :3]
            depth = colors[0, ..., 3]
            alpha = alphas[0, ..., 0]
            attrs = None
            if attributes is not None:
                a = torch.from_numpy(np.ascontiguousarray(attributes, dtype=np.float32)).to(self.device)
                out, _, _ = gsplat.rasterization(colors=a, sh_degree=None, render_mode="RGB", **common)
                attrs = out[0].cpu().numpy().astype(np.float32)
            ids = None
            if want_ids:
                ids = torch_cpu.render(scene, camera, want_ids=True, chunk=self.chunk).max_weight_id
        return Frame(
            rgb=rgb.cpu().numpy().astype(np.float32),
            depth_m=torch.where(alpha > 0, depth, torch.zeros_like(depth)).cpu().numpy().astype(np.float32),
            alpha=alpha.cpu().numpy().astype(np.float32),
            attributes=attrs,
            max_weight_id=ids,
        )
