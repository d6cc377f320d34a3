"""Render benchmark: the batched torch_cpu compositor against a per-tile Python-loop baseline.

Scene: a synthetic room (6 x 4 x 3 m box) whose walls, floor and ceiling carry N Gaussians (log-normal scales
shrinking with 1/sqrt(N) so the surfaces stay closed, logit-normal opacities, SH degree 3), seen from inside at
70 degrees horizontal field of view. Both compositors share projection, SH and tile binning; the baseline then
loops over the tiles in Python and composites each tile's whole sorted list at once (a (256, n) alpha matrix,
cumulative product, weights). A second, sequential baseline transcribes the classic kernel: a Python loop over
tiles and over each tile's sorted Gaussians; it runs under a time budget on a random sample of tiles and its
full-frame time is extrapolated from the share of (tile, Gaussian) pairs it got through ("visited").
Times are wall-clock; CPU time (all threads) is printed beside them because the machine's cores may be shared."""

from __future__ import annotations

import gc
import math
import os
import resource
import threading
import time
from dataclasses import dataclass

import numpy as np
import torch

from asbuilt.core.cameras import look_at

from . import torch_cpu
from .gaussians import Gaussians
from .torch_cpu import ALPHA_MAX, ALPHA_MIN, T_MIN, TILE


def synthetic_room(n: int, seed: int = 0) -> Gaussians:
    """N Gaussians on the six faces of a 6 x 4 x 3 m room centred at (0, 0, 1.5), z up."""
    rng = np.random.default_rng(seed)
    size = np.array([6.0, 4.0, 3.0])
    lo = np.array([-3.0, -2.0, 0.0])
    areas = np.array([size[1] * size[2], size[1] * size[2], size[0] * size[2], size[0] * size[2],
                      size[0] * size[1], size[0] * size[1]])
    face = rng.choice(6, size=n, p=areas / areas.sum())
    pts = lo + rng.random((n, 3)) * size
    axis = face // 2
    side = face % 2
    pts[np.arange(n), axis] = lo[axis] + side * size[axis]
    spacing = math.sqrt(areas.sum() / n)
    scales = np.exp(rng.normal(math.log(0.8 * spacing), 0.5, (n, 3)))
    scales[np.arange(n), axis] *= 0.1
    q = rng.normal(size=(n, 4))
    q[:, 0] += 4.0
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    opac = 1.0 / (1.0 + np.exp(-rng.normal(1.0, 1.5, n)))
    sh = np.zeros((n, 16, 3))
    sh[:, 0] = rng.normal(0.0, 1.0, (n, 3))
    sh[:, 1:] = rng.normal(0.0, 0.05, (n, 15, 3))
    return Gaussians.from_arrays(pts, q, scales, opac, sh, 3)


def room_camera(width: int, height: int):
    """A camera inside the room looking at a far corner, 70 degrees horizontal field of view."""
    return look_at((1.5, 1.0, 1.4), (-3.0, -2.0, 1.0), (0, 0, 1), width, height, 70.0)


def _tile_setup(bins: torch_cpu.Bins, feats: torch.Tensor) -> tuple[int, int, torch.Tensor, torch.Tensor, torch.Tensor]:
    """What both baseline compositors start from: (tile count, feature count F, output (tiles, 256, F + 1) with
    transmittance 1, in-tile pixel-centre x and y (16, 16))."""
    n_tiles = bins.tiles_x * bins.tiles_y
    F = feats.shape[1]
    out = torch.zeros(n_tiles, TILE * TILE, F + 1)
    out[:, :, F] = 1.0
    pix = torch.arange(TILE, dtype=torch.float32) + 0.5
    yy, xx = torch.meshgrid(pix, pix, indexing="ij")
    return n_tiles, F, out, xx, yy


def composite_per_tile(proj: torch_cpu.Projected, bins: torch_cpu.Bins, feats: torch.Tensor) -> torch.Tensor:
    """Baseline compositor: a Python loop over tiles; each tile composites its sorted list in one go.
    Returns acc (tiles, 256, F + 1) with the final transmittance in the last channel."""
    n_tiles, F, out, xx, yy = _tile_setup(bins, feats)
    counts = bins.count.tolist()
    starts = bins.start.tolist()
    for t in range(n_tiles):
        if counts[t] == 0:
            continue
        g = bins.gauss[starts[t] : starts[t] + counts[t]]
        ox, oy = (t % bins.tiles_x) * TILE, (t // bins.tiles_x) * TILE
        dx = (ox + xx).reshape(-1, 1) - proj.mean2d[g, 0]
        dy = (oy + yy).reshape(-1, 1) - proj.mean2d[g, 1]
        cn = proj.conic[g]
        sigma = 0.5 * (cn[:, 0] * dx * dx + cn[:, 2] * dy * dy) + cn[:, 1] * dx * dy
        # Same exponent clamp as torch_cpu (keeps exp out of slow denormals), so only the structure differs.
        alpha = torch.clamp_max(proj.opacity[g] * torch.exp(-sigma.clamp_max(10.0)), ALPHA_MAX)
        alpha = torch.where(alpha >= ALPHA_MIN, alpha, 0.0)
        t_after = torch.cumprod(1.0 - alpha, dim=1)
        alpha = alpha * (t_after >= T_MIN)
        t_before = torch.cat([torch.ones(TILE * TILE, 1), t_after[:, :-1]], dim=1)
        w = alpha * t_before
        out[t, :, :F] = w @ feats[g]
        out[t, :, F] = torch.prod(1.0 - alpha, dim=1)
    return out


def composite_per_tile_sequential(proj: torch_cpu.Projected, bins: torch_cpu.Bins, feats: torch.Tensor,
                                  budget_s: float = math.inf, seed: int = 0) -> tuple[torch.Tensor, float]:
    """Baseline compositor transcribed from the classic kernel: a Python loop over tiles and, inside each tile,
    over its sorted Gaussians, updating the tile's 256 pixels front to back (stops when all are done).

    Tiles are visited in a random order; when `budget_s` runs out the rest is skipped. Returns (acc as in
    composite_per_tile, share of the (tile, Gaussian) pairs that were visited or skipped as done)."""
    n_tiles, F, out, xx, yy = _tile_setup(bins, feats)
    xx, yy = xx.reshape(-1), yy.reshape(-1)
    counts = bins.count.tolist()
    starts = bins.start.tolist()
    total = max(1, sum(counts))
    done_pairs = 0
    t_end = time.perf_counter() + budget_s
    for t in np.random.default_rng(seed).permutation(n_tiles).tolist():
        if counts[t] == 0:
            continue
        if time.perf_counter() > t_end:
            break
        ox, oy = (t % bins.tiles_x) * TILE, (t // bins.tiles_x) * TILE
        T = torch.ones(TILE * TILE)
        acc = torch.zeros(TILE * TILE, F)
        active = torch.ones(TILE * TILE, dtype=torch.bool)
        for g in bins.gauss[starts[t] : starts[t] + counts[t]].tolist():
            dx = ox + xx - proj.mean2d[g, 0]
            dy = oy + yy - proj.mean2d[g, 1]
            c = proj.conic[g]
            sigma = 0.5 * (c[0] * dx * dx + c[2] * dy * dy) + c[1] * dx * dy
            alpha = torch.clamp_max(proj.opacity[g] * torch.exp(-sigma.clamp_max(10.0)), ALPHA_MAX)
            alpha = torch.where((alpha >= ALPHA_MIN) & active, alpha, 0.0)
            t_next = T * (1.0 - alpha)
            stop = t_next < T_MIN
            alpha = torch.where(stop, 0.0, alpha)
            acc += (alpha * T)[:, None] * feats[g]
            T = torch.where(stop, T, t_next)
            active &= ~stop
            if not bool(active.any()):
                break
        out[t, :, :F] = acc
        out[t, :, F] = T
        done_pairs += counts[t]
    return out, done_pairs / total


class _PeakRss:
    """Samples the process RSS every 2 ms; `peak_mb` is the largest seen above the starting value."""

    def __init__(self) -> None:
        self._stop = threading.Event()
        self.base = self._rss()
        self.peak = self.base
        self._t = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _rss() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize()

    def _run(self) -> None:
        while not self._stop.wait(0.002):
            self.peak = max(self.peak, self._rss())

    def __enter__(self) -> "_PeakRss":
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self._rss())

    @property
    def peak_mb(self) -> float:
        return (self.peak - self.base) / 2**20


@dataclass
class Row:
    """One benchmark line: ms per frame and peak extra memory for both compositors."""

    n: int
    width: int
    height: int
    pairs: int
    fast_ms: float
    fast_cpu_ms: float
    fast_mb: float
    base_ms: float
    base_cpu_ms: float
    base_mb: float
    psnr_db: float
    seq_ms: float = math.nan
    seq_share: float = math.nan

    @property
    def speedup(self) -> float:
        return self.base_ms / self.fast_ms if self.fast_ms > 0 else math.inf

    @property
    def seq_speedup(self) -> float:
        return self.seq_ms / self.fast_ms if self.fast_ms > 0 else math.inf


def _time(fn, repeats: int) -> tuple[float, float, float, object]:
    """(best wall ms, CPU ms of that run summed over threads, peak extra RSS MB, result)."""
    gc.collect()
    best, best_cpu = math.inf, math.inf
    peak = 0.0
    result = None
    for _ in range(repeats):
        with _PeakRss() as mem:
            c0, t0 = time.process_time(), time.perf_counter()
            result = fn()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best:
            best, best_cpu = wall, cpu
        peak = max(peak, mem.peak_mb)
    return best * 1000.0, best_cpu * 1000.0, peak, result


def run_one(g: Gaussians, width: int, height: int, repeats: int = 2, baseline: bool = True,
            chunk: int = 64, seq_budget_s: float = 20.0, workers: int = 1) -> Row:
    """Time the full torch_cpu frame and the same frame with the per-tile baseline compositor."""
    cam = room_camera(width, height)

    def fast() -> torch.Tensor:
        with torch.no_grad():
            return torch.from_numpy(torch_cpu.render(g, cam, want_ids=False, chunk=chunk, workers=workers).rgb)

    def base() -> torch.Tensor:
        with torch.no_grad():
            proj, _ = torch_cpu.project(g, cam)
            feats = torch.cat([torch_cpu.view_colours(g, proj.ids, cam), proj.depth[:, None]], dim=1)
            bins = torch_cpu.bin_tiles(proj, width, height)
            acc = composite_per_tile(proj, bins, feats)
            img = torch_cpu._untile(acc, bins.tiles_x, bins.tiles_y, width, height)
            bg = torch.tensor(cam.background, dtype=torch.float32)
            return img[..., :3] + img[..., -1:] * bg

    with torch.no_grad():
        proj, _ = torch_cpu.project(g, cam)
        pairs = int(torch_cpu.bin_tiles(proj, width, height).gauss.numel())
    fast_ms, fast_cpu, fast_mb, img_fast = _time(fast, repeats)
    if baseline:
        base_ms, base_cpu, base_mb, img_base = _time(base, 1)
        mse = float(((img_fast - img_base) ** 2).mean())
        psnr = 10 * math.log10(1.0 / mse) if mse > 0 else math.inf
    else:
        base_ms, base_cpu, base_mb, psnr = math.nan, math.nan, math.nan, math.nan
    seq_ms, share = math.nan, math.nan
    if seq_budget_s > 0:
        with torch.no_grad():
            proj, _ = torch_cpu.project(g, cam)
            feats = torch.cat([torch_cpu.view_colours(g, proj.ids, cam), proj.depth[:, None]], dim=1)
            bins = torch_cpu.bin_tiles(proj, width, height)
            t0 = time.perf_counter()
            _, share = composite_per_tile_sequential(proj, bins, feats, budget_s=seq_budget_s)
            seq_ms = (time.perf_counter() - t0) * 1000.0 / max(share, 1e-9)
    return Row(len(g), width, height, pairs, fast_ms, fast_cpu, fast_mb, base_ms, base_cpu, base_mb, psnr,
               seq_ms, share)


def run(sizes: list[int], resolutions: list[tuple[int, int]], threads: int = 2, repeats: int = 2,
        chunk: int = 64, seq_budget_s: float = 20.0, workers: int = 1, out=print) -> list[Row]:
    """Run every (size, resolution) pair and print one line each."""
    torch.set_num_threads(threads)
    load = os.getloadavg()[0]
    out(f"render bench: torch {torch.__version__}, {torch.get_num_threads()} intra-op threads, {workers} "
        f"compositing workers, chunk {chunk}; "
        f"synthetic room scene; best of {repeats} (baseline: 1 run); {os.cpu_count()} CPUs, load {load:.1f}")
    out(f"{'gaussians':>10} {'size':>10} {'pairs':>9} {'torch_cpu ms':>13} {'(cpu)':>7} {'MB':>6} "
        f"{'per-tile ms':>12} {'(cpu)':>7} {'MB':>6} {'speed-up':>9} {'PSNR dB':>8} "
        f"{'sequential ms':>14} {'visited':>8} {'speed-up':>9}")
    rows = []
    for n in sizes:
        g = synthetic_room(n)
        for w, h in resolutions:
            r = run_one(g, w, h, repeats=repeats, chunk=chunk, seq_budget_s=seq_budget_s, workers=workers)
            rows.append(r)
            out(f"{r.n:>10} {f'{w}x{h}':>10} {r.pairs:>9} {r.fast_ms:>13.1f} {r.fast_cpu_ms:>7.0f} "
                f"{r.fast_mb:>6.0f} {r.base_ms:>12.1f} {r.base_cpu_ms:>7.0f} {r.base_mb:>6.0f} "
                f"{r.speedup:>8.1f}x {r.psnr_db:>8.1f} {r.seq_ms:>14.0f} {r.seq_share:>8.0%} {r.seq_speedup:>8.1f}x")
        del g
        gc.collect()
    return rows
