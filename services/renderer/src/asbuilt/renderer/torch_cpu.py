"""The `torch_cpu` backend: vectorised EWA tile rasteriser for 3D Gaussians (also runs on any torch device).

Pipeline (all tensor ops, no Python loop over Gaussians or tiles):
1. project: camera-space means, 3D covariance R(q) S S R(q)^T, EWA 2D covariance J W Sigma W^T J^T + 0.3 I,
   conic, and the exact screen-space box where opacity * exp(-sigma) >= 1/255;
2. colour: spherical harmonics (degree 0-3) for the direction camera -> Gaussian, + 0.5, clamped at 0;
3. bin: one (tile, Gaussian) pair per 16x16 tile a box touches, sorted by (tile, depth);
4. composite: all tiles at once, walking their sorted lists in chunks of `chunk` Gaussians; inside a chunk the
   transmittance is a cumulative product, and a tile leaves the batch when its list ends or every pixel is done.

Compositing rules (classic 3DGS): pixel centres at (x + 0.5, y + 0.5); alpha = min(0.999, o * exp(-sigma));
alpha < 1/255 is skipped; a Gaussian that would bring the transmittance below 1e-4 is not added and ends
that pixel. Depth is the expected camera-space z, normalised by alpha.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from asbuilt.core.messages import Camera

from .gaussians import Frame, Gaussians

TILE = 16
NEAR_PLANE = 0.01
LOWPASS = 0.3
ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.999
T_MIN = 1e-4
_ALPHA_BELOW = float(np.nextafter(np.float32(ALPHA_MIN), np.float32(0)))
_T_BELOW = float(np.nextafter(np.float32(T_MIN), np.float32(0)))

SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
SH_C3 = (
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
)


def sh_basis(dirs: torch.Tensor, degree: int) -> torch.Tensor:
    """Real SH basis of the 3DGS convention for unit directions (M, 3) -> (M, (degree + 1) ** 2)."""
    x, y, z = dirs.unbind(-1)
    out = [torch.full_like(x, SH_C0)]
    if degree >= 1:
        out += [-SH_C1 * y, SH_C1 * z, -SH_C1 * x]
    if degree >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [
            SH_C2[0] * xy,
            SH_C2[1] * yz,
            SH_C2[2] * (2.0 * zz - xx - yy),
            SH_C2[3] * xz,
            SH_C2[4] * (xx - yy),
        ]
    if degree >= 3:
        out += [
            SH_C3[0] * y * (3.0 * xx - yy),
            SH_C3[1] * xy * z,
            SH_C3[2] * y * (4.0 * zz - xx - yy),
            SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
            SH_C3[4] * x * (4.0 * zz - xx - yy),
            SH_C3[5] * z * (xx - yy),
            SH_C3[6] * x * (xx - 3.0 * yy),
        ]
    return torch.stack(out, dim=-1)


def sh_to_rgb(sh: torch.Tensor, dirs: torch.Tensor, degree: int) -> torch.Tensor:
    """Colour (M, 3) = max(sum_k basis_k(dir) * sh[:, k] + 0.5, 0) for sh (M, K, 3) and unit dirs (M, 3)."""
    degree = min(degree, int(math.isqrt(sh.shape[1])) - 1)
    basis = sh_basis(dirs, degree)
    k = basis.shape[-1]
    return (torch.einsum("mk,mkc->mc", basis, sh[:, :k]) + 0.5).clamp_min(0.0)


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (M, 4) w, x, y, z -> rotation matrices (M, 3, 3)."""
    w, x, y, z = quats.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(-1, 3, 3)


@dataclass(frozen=True, eq=False)
class Projected:
    """The M Gaussians that survive culling, sorted front to back.

    ids (M,) int64 index into the input Gaussians; mean2d (M, 2) pixels; conic (M, 3) inverse 2D covariance
    (a, b, c) with sigma = 0.5 (a dx^2 + c dy^2) + b dx dy; opacity (M,); depth (M,) camera z;
    box (M, 4) int64 tile range x0, x1, y0, y1 (inclusive)."""

    ids: torch.Tensor
    mean2d: torch.Tensor
    conic: torch.Tensor
    opacity: torch.Tensor
    depth: torch.Tensor
    box: torch.Tensor


def camera_tensors(camera: Camera, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """(K (3, 3), world_to_camera (4, 4)) float32 tensors of a camera."""
    K = torch.tensor(camera.K_array, dtype=torch.float32, device=device)
    T = torch.tensor(camera.world_to_camera_array, dtype=torch.float32, device=device)
    return K, T


def project(g: Gaussians, camera: Camera) -> tuple[Projected, torch.Tensor]:
    """EWA-project the Gaussians into `camera`; returns the visible ones sorted by depth, plus the
    keep mask (N,) bool over the input. Culls z < 0.01, degenerate covariances, opacity < 1/255 and
    boxes entirely outside the image."""
    dev = g.means.device
    K, T = camera_tensors(camera, dev)
    W, H = camera.width, camera.height
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    R, t = T[:3, :3], T[:3, 3]
    pc = g.means @ R.T + t
    x, y, z = pc.unbind(-1)
    keep = (z > NEAR_PLANE) & (g.opacities > ALPHA_MIN)
    zs = torch.where(keep, z, torch.ones_like(z))

    M = quat_to_rotmat(g.quats) * g.scales[:, None, :]
    cov_c = R @ (M @ M.transpose(1, 2)) @ R.T

    lim_x_pos = (W - cx) / fx + 0.3 * (0.5 * W / fx)
    lim_x_neg = cx / fx + 0.3 * (0.5 * W / fx)
    lim_y_pos = (H - cy) / fy + 0.3 * (0.5 * H / fy)
    lim_y_neg = cy / fy + 0.3 * (0.5 * H / fy)
    tx = torch.clamp(x / zs, -lim_x_neg, lim_x_pos) * zs
    ty = torch.clamp(y / zs, -lim_y_neg, lim_y_pos) * zs
    zero = torch.zeros_like(zs)
    J = torch.stack(
        [fx / zs, zero, -fx * tx / (zs * zs), zero, fy / zs, -fy * ty / (zs * zs)], dim=-1
    ).reshape(-1, 2, 3)
    cov2 = J @ cov_c @ J.transpose(1, 2)
    a = cov2[:, 0, 0] + LOWPASS
    b = cov2[:, 0, 1]
    c = cov2[:, 1, 1] + LOWPASS
    det = a * c - b * b
    keep &= det > 0
    dets = torch.where(keep, det, torch.ones_like(det))
    conic = torch.stack([c / dets, -b / dets, a / dets], dim=-1)
    mx = fx * x / zs + cx
    my = fy * y / zs + cy

    ext = torch.sqrt(2.0 * torch.log(torch.clamp(g.opacities, min=ALPHA_MIN) * 255.0))
    rx = ext * torch.sqrt(a.clamp_min(0))
    ry = ext * torch.sqrt(c.clamp_min(0))
    keep &= (mx + rx > 0) & (mx - rx < W) & (my + ry > 0) & (my - ry < H)
    keep &= torch.isfinite(mx) & torch.isfinite(my) & torch.isfinite(conic).all(-1)

    idx = torch.nonzero(keep).squeeze(1)
    idx = idx[torch.argsort(z[idx], stable=True)]
    tiles_x, tiles_y = -(-W // TILE), -(-H // TILE)
    mxs, mys, rxs, rys = mx[idx], my[idx], rx[idx], ry[idx]
    box = torch.stack(
        [
            torch.floor((mxs - rxs) / TILE).clamp(0, tiles_x - 1),
            torch.floor((mxs + rxs) / TILE).clamp(0, tiles_x - 1),
            torch.floor((mys - rys) / TILE).clamp(0, tiles_y - 1),
            torch.floor((mys + rys) / TILE).clamp(0, tiles_y - 1),
        ],
        dim=-1,
    ).long()
    proj = Projected(
        ids=idx,
        mean2d=torch.stack([mxs, mys], dim=-1),
        conic=conic[idx],
        opacity=g.opacities[idx],
        depth=z[idx],
        box=box,
    )
    return proj, keep


def view_colours(g: Gaussians, ids: torch.Tensor, camera: Camera) -> torch.Tensor:
    """SH colour (M, 3) of Gaussians `ids` seen from the camera centre."""
    campos = torch.tensor(camera.position, dtype=torch.float32, device=g.means.device)
    d = g.means[ids] - campos
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return sh_to_rgb(g.sh[ids], d, g.sh_degree)


@dataclass(frozen=True, eq=False)
class Bins:
    """Tile lists: `gauss` (P,) int64 index into Projected, grouped by tile and front to back inside each;
    tile t owns gauss[start[t] : start[t] + count[t]]. tiles_x * tiles_y tiles in row-major order."""

    gauss: torch.Tensor
    start: torch.Tensor
    count: torch.Tensor
    tiles_x: int
    tiles_y: int


def bin_tiles(proj: Projected, width: int, height: int) -> Bins:
    """Expand each Gaussian into the tiles its box covers and sort the pairs by (tile, depth)."""
    tiles_x, tiles_y = -(-width // TILE), -(-height // TILE)
    n_tiles = tiles_x * tiles_y
    dev = proj.box.device
    m = proj.box.shape[0]
    x0, x1, y0, y1 = proj.box.unbind(-1)
    nx = x1 - x0 + 1
    cnt = nx * (y1 - y0 + 1)
    gid = torch.repeat_interleave(torch.arange(m, device=dev), cnt)
    first = torch.cumsum(cnt, 0) - cnt
    local = torch.arange(gid.shape[0], device=dev) - first[gid]
    nxg = nx[gid]
    tile = (y0[gid] + local // nxg) * tiles_x + x0[gid] + local % nxg
    key = tile * max(m, 1) + gid
    key = torch.sort(key).values
    count = torch.bincount(tile, minlength=n_tiles)
    start = torch.cumsum(count, 0) - count
    return Bins(gauss=key % max(m, 1), start=start, count=count, tiles_x=tiles_x, tiles_y=tiles_y)


@dataclass
class _TileState:
    """Per-tile compositing state over T tiles of 256 pixels (row-major inside a tile).

    trans (T, 256) transmittance carried into the next chunk, 0 once a pixel is done;
    final (T, 256) the transmittance a done pixel stopped at (1 elsewhere until the end);
    acc (T, 256, F) sum of w_i feats_i; best_w / best_id (T, 256) largest weight so far and its Gaussian id."""

    trans: torch.Tensor
    final: torch.Tensor
    acc: torch.Tensor
    best_w: torch.Tensor
    best_id: torch.Tensor

    def final_transmittance(self) -> torch.Tensor:
        """(T, 256) transmittance at the end of compositing."""
        return torch.where(self.trans > 0, self.trans, self.final)


def composite(
    proj: Projected,
    bins: Bins,
    feats: torch.Tensor,
    *,
    want_ids: bool,
    chunk: int = 64,
    max_elements: int = 1 << 19,
    workers: int = 1,
) -> _TileState:
    """Front-to-back composite of every tile in batched form.

    feats (M, F) per-projected-Gaussian values composited with the weights w_i = alpha_i T_i.
    Tiles are taken in groups small enough that one (tiles, 256, chunk) working tensor holds about
    `max_elements` floats (cache-sized); each group walks its tiles' lists `chunk` Gaussians at a time and a
    tile leaves the group when its list ends or all its pixels are done. workers > 1 composites groups on that
    many Python threads (torch releases the GIL inside each op), which scales better on busy cores than
    torch's intra-op threads, whose per-op barriers stall when a core is taken away."""
    dev = feats.device
    n_tiles = bins.tiles_x * bins.tiles_y
    P = TILE * TILE
    F = feats.shape[1]
    state = _TileState(
        trans=torch.ones(n_tiles, P, device=dev),
        final=torch.ones(n_tiles, P, device=dev),
        acc=torch.zeros(n_tiles, P, F, device=dev),
        best_w=torch.zeros(n_tiles, P, device=dev),
        best_id=torch.full((n_tiles, P), -1, dtype=torch.int64, device=dev),
    )
    if bins.gauss.numel() == 0:
        return state
    pix = torch.arange(TILE, device=dev, dtype=torch.float32) + 0.5
    tile_ox = (torch.arange(n_tiles, device=dev) % bins.tiles_x).float() * TILE
    tile_oy = (torch.arange(n_tiles, device=dev) // bins.tiles_x).float() * TILE
    ar = torch.arange(chunk, device=dev)
    last = bins.gauss.shape[0] - 1
    group = max(1, max_elements // (P * chunk))
    # Per-Gaussian terms of log(alpha) = log(o) - 0.5 a dx^2 - b dx dy - 0.5 c dy^2; one padded slot at the end
    # has log(o) = -inf and contributes nothing.
    cn = proj.conic
    params = torch.cat(
        [
            torch.stack([proj.mean2d[:, 0], proj.mean2d[:, 1], -0.5 * cn[:, 0], -cn[:, 1], -0.5 * cn[:, 2],
                         torch.log(proj.opacity)], dim=1),
            torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, -math.inf]], device=dev),
        ]
    )
    feats = torch.cat([feats, torch.zeros(1, F, device=dev)])
    ids = torch.cat([proj.ids, torch.full((1,), -1, dtype=torch.int64, device=dev)])
    pad = params.shape[0] - 1
    end = bins.start + bins.count

    order = torch.argsort(bins.count, descending=True)
    order = order[bins.count[order] > 0]
    groups = [order[g0 : g0 + group] for g0 in range(0, order.shape[0], group)]

    def run_groups(mine: list[torch.Tensor]) -> None:
        for active in mine:
            offset = 0
            while active.numel():
                pos = bins.start[active, None] + offset + ar
                gi = torch.where(pos < end[active, None], bins.gauss[pos.clamp(max=last)], pad)
                _composite_chunk(state, active, gi, params, feats, ids, tile_ox, tile_oy, pix, want_ids)
                offset += chunk
                alive = (bins.count[active] > offset) & (state.trans[active] > 0).any(dim=1)
                active = active[alive]

    if workers <= 1 or len(groups) < 2:
        run_groups(groups)
    else:
        # Groups hold disjoint tiles, so workers write disjoint rows of the state; heaviest groups come first
        # and are dealt round-robin.
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="composite") as pool:
            for f in [pool.submit(run_groups, groups[k::workers]) for k in range(workers)]:
                f.result()
    return state


def _composite_chunk(
    state: _TileState,
    active: torch.Tensor,
    gi: torch.Tensor,
    params: torch.Tensor,
    feats: torch.Tensor,
    ids: torch.Tensor,
    tile_ox: torch.Tensor,
    tile_oy: torch.Tensor,
    pix: torch.Tensor,
    want_ids: bool,
) -> None:
    """Composite one chunk, gi (A, B) Gaussians for A tiles, into `state` in place.

    Working layout (A, 256, B). Masks are folded into arithmetic (threshold / minimum) because boolean
    kernels on large tensors are several times slower than plain float ones on the CPU."""
    A, B = gi.shape
    P = TILE * TILE
    mx, my, qa, qb, qc, logo = params[gi].unbind(-1)  # each (A, B)
    dx = tile_ox[active][:, None, None] + pix[None, :, None] - mx[:, None, :]  # (A, 16 columns, B)
    dy = tile_oy[active][:, None, None] + pix[None, :, None] - my[:, None, :]  # (A, 16 rows, B)
    row = (qc[:, None, :] * dy * dy).add_(logo[:, None, :])
    col = qa[:, None, :] * dx * dx
    cross = qb[:, None, :] * dy
    alpha = torch.addcmul(row[:, :, None, :] + col[:, None, :, :], cross[:, :, None, :], dx[:, None, :, :])
    # log(alpha) below -10 gives alpha < 1/255 anyway; clamping first keeps exp away from slow denormals.
    alpha = alpha.clamp_min_(-10.0).exp_().clamp_max_(ALPHA_MAX).reshape(A, P, B)
    alpha = F.threshold(alpha, _ALPHA_BELOW, 0.0)  # alpha < 1/255 is skipped
    t0 = state.trans[active]  # (A, P); 0 for pixels that are already done
    t_after = torch.cumprod(torch.rsub(alpha, 1.0), dim=2).mul_(t0[:, :, None])
    kept = F.threshold(t_after, _T_BELOW, 0.0)  # 0 from the first Gaussian that would bring T below 1e-4
    w = torch.empty_like(t_after)
    torch.sub(t0, t_after[:, :, 0], out=w[:, :, 0])
    torch.sub(t_after[:, :, :-1], t_after[:, :, 1:], out=w[:, :, 1:])
    torch.minimum(w, kept.mul_(1e4), out=w)  # w_i = T_before - T_after where kept, else 0
    last_kept = kept[:, :, -1] > 0
    t_new = torch.where(last_kept, t_after[:, :, -1], t0 - w.sum(dim=2))
    finished = ~last_kept & (t0 > 0)
    state.acc[active] += torch.bmm(w, feats[gi])
    state.final[active] = torch.where(finished, t_new, state.final[active])
    state.trans[active] = torch.where(finished, 0.0, t_new)
    if want_ids:
        # Arg-max by integer max over keys = weight bits with the low mantissa bits replaced by (B - 1 - slot):
        # positive floats order like their bit patterns, and equal (truncated) weights favour the earlier slot.
        bits = max(1, (B - 1).bit_length())
        low = (1 << bits) - 1
        slot = torch.arange(B - 1, -1, -1, dtype=torch.int32, device=w.device)
        key = (w.view(torch.int32) & ~low).bitwise_or_(slot).amax(dim=2)  # (A, P)
        wmax = (key & ~low).view(torch.float32)
        arg = (B - 1 - (key & low)).long()
        best = state.best_w[active]
        better = wmax > best
        state.best_w[active] = torch.where(better, wmax, best)
        cand = ids[gi.gather(1, arg)]
        state.best_id[active] = torch.where(better, cand, state.best_id[active])


def _untile(x: torch.Tensor, tiles_x: int, tiles_y: int, width: int, height: int) -> torch.Tensor:
    """(tiles, 256, ...) -> (height, width, ...)."""
    rest = x.shape[2:]
    x = x.reshape(tiles_y, tiles_x, TILE, TILE, *rest).transpose(1, 2)
    return x.reshape(tiles_y * TILE, tiles_x * TILE, *rest)[:height, :width]


def render(
    g: Gaussians,
    camera: Camera,
    *,
    attributes: torch.Tensor | None = None,
    want_ids: bool = True,
    chunk: int = 64,
    workers: int = 1,
) -> Frame:
    """Render one view. attributes (N, C) float32 per-Gaussian values composited with the colour weights;
    workers: compositing threads (see `composite`)."""
    proj, _ = project(g, camera)
    colours = view_colours(g, proj.ids, camera)
    parts = [colours, proj.depth[:, None]]
    if attributes is not None:
        parts.append(attributes.to(colours.device, torch.float32)[proj.ids])
    feats = torch.cat(parts, dim=1)
    bins = bin_tiles(proj, camera.width, camera.height)
    st = composite(proj, bins, feats, want_ids=want_ids, chunk=chunk, workers=workers)
    W, H = camera.width, camera.height
    trans = _untile(st.final_transmittance(), bins.tiles_x, bins.tiles_y, W, H)
    acc = _untile(st.acc, bins.tiles_x, bins.tiles_y, W, H)
    alpha = 1.0 - trans
    bg = torch.tensor(camera.background, dtype=torch.float32, device=acc.device)
    rgb = acc[..., :3] + trans[..., None] * bg
    depth = torch.where(alpha > 0, acc[..., 3] / alpha.clamp_min(1e-12), torch.zeros_like(alpha))
    attrs = acc[..., 4:] if attributes is not None else None
    ids = _untile(st.best_id, bins.tiles_x, bins.tiles_y, W, H).to(torch.int32) if want_ids else None
    return Frame(
        rgb=rgb.cpu().numpy().astype(np.float32),
        depth_m=depth.cpu().numpy().astype(np.float32),
        alpha=alpha.cpu().numpy().astype(np.float32),
        attributes=None if attrs is None else attrs.contiguous().cpu().numpy().astype(np.float32),
        max_weight_id=None if ids is None else ids.cpu().numpy(),
    )


class TorchCpuBackend:
    """Embedded default backend: the vectorised tile rasteriser on the CPU (or any torch device)."""

    name = "torch_cpu"

    def __init__(self, device: str = "cpu", chunk: int = 64, threads: int = 0, workers: int = 1) -> None:
        """threads > 0 sets torch's intra-op threads (process-wide); workers > 1 composites on that many
        Python threads instead (pair it with threads=1 on shared cores)."""
        self.device = torch.device(device)
        self.chunk = chunk
        self.workers = max(1, workers)
        if threads > 0:
            torch.set_num_threads(threads)

    def prepare(self, splat: object) -> Gaussians:
        """Move a Splat's arrays to this backend's device once (cached by the service)."""
        return Gaussians.from_splat(splat, device=self.device)

    def render(self, scene: Gaussians, camera: Camera, attributes: np.ndarray | None = None, want_ids: bool = True) -> Frame:
        """Render one view of prepared Gaussians; attributes (N, C) float32 or None."""
        attr = None if attributes is None else torch.from_numpy(np.ascontiguousarray(attributes, dtype=np.float32))
        with torch.no_grad():
            return render(scene, camera, attributes=attr, want_ids=want_ids, chunk=self.chunk, workers=self.workers)
