"""Turn the site mesh into data: surface-aligned Gaussians (the splat, site frame) and a laser scan from a few
stations with first-hit visibility, range noise and colour (the cloud, site frame)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asbuilt.core.errors import BackendUnavailable

from .materials import Material, Texture
from .mesh import Mesh

SPLAT_DENSITY = {
    "wall": 500.0, "floor": 440.0, "ceiling": 440.0, "door": 1200.0, "window": 1500.0, "partition": 1000.0,
    "light": 2500.0, "vent": 4000.0, "urinal": 3000.0, "basin": 3000.0, "pipe": 2500.0, "valve": 8000.0,
    "sprinkler": 60000.0,
}
"""Gaussians per square metre of surface by category (small parts get more so they keep their shape)."""

MIN_GAUSSIANS = {"sprinkler": 250, "valve": 400, "vent": 300, "light": 300}


@dataclass
class GaussianSamples:
    """Gaussians in the site frame: means (N, 3) m, rotations (N, 3, 3) whose third column is the surface
    normal, scales (N, 3) m (smallest along the normal), opacities (N,), rgb (N, 3) in 0..1, instance (N,)."""

    means: np.ndarray
    rotations: np.ndarray
    scales: np.ndarray
    opacities: np.ndarray
    rgb: np.ndarray
    instance: np.ndarray


@dataclass
class ScanSamples:
    """Laser points in the site frame: xyz (N, 3) m, rgb (N, 3) uint8, instance (N,) int32 (-1 none),
    station (N,) index of the scanner that measured each point."""

    xyz: np.ndarray
    rgb: np.ndarray
    instance: np.ndarray
    station: np.ndarray


_R2 = 1.0 / np.array([1.32471795724474602596, 1.32471795724474602596 ** 2])


def _barycentric(rng: np.random.Generator, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric weights (b1, b2) of counts[t] well-spread samples in each triangle t: a randomly shifted R2
    low-discrepancy sequence in the unit square, mapped area-uniformly onto the triangle (fewer holes than
    independent random samples, so the splat covers its surfaces without gaps)."""
    n = int(counts.sum())
    starts = np.cumsum(counts) - counts
    k = np.arange(n) - np.repeat(starts, counts)
    shift = np.repeat(rng.random((len(counts), 2)), counts, axis=0)
    uv = np.mod(shift + k[:, None] * _R2, 1.0)
    s = np.sqrt(uv[:, 0])
    return s * (1.0 - uv[:, 1]), s * uv[:, 1]


def _subdivided(mesh: Mesh, max_area: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triangles split 4-way at edge midpoints until none exceeds max_area (m^2): corners (T, 3, 3), normals
    (T, 3), source triangle index (T,) and areas (T,)."""
    tri = mesh.vertices[mesh.triangles]
    src = np.arange(len(tri))
    area = mesh.area.copy()
    while (big := area > max_area).any():
        t = tri[big]
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        parts = np.concatenate([np.stack(x, 1) for x in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
        tri = np.concatenate([tri[~big], parts])
        src = np.concatenate([src[~big], np.tile(src[big], 4)])
        area = np.concatenate([area[~big], np.tile(area[big] / 4, 4)])
    return tri, mesh.normal[src], src, area


def sample_gaussians(mesh: Mesh, categories: list[str], materials: list[Material], texture: Texture,
                     rng: np.random.Generator, density_scale: float = 1.0, floaters: float = 0.002) -> GaussianSamples:
    """Area-weighted Gaussians on every triangle, densities per category (SPLAT_DENSITY x density_scale),
    discs with their smallest axis on the surface normal and a random in-plane orientation; plus a small
    share of faint floaters (instance -1) as a real reconstruction has."""
    cat = np.asarray(categories, dtype=object)
    tri_cat = cat[mesh.instance]
    dens = np.array([SPLAT_DENSITY[c] for c in tri_cat]) * density_scale
    inst_area = np.bincount(mesh.instance, weights=mesh.area, minlength=len(categories))
    minimum = np.array([MIN_GAUSSIANS.get(c, 0) for c in categories], dtype=float)
    boost = np.maximum(1.0, minimum / np.maximum(inst_area * np.array([SPLAT_DENSITY[c] for c in categories])
                                                 * density_scale, 1e-9))
    dens = dens * boost[mesh.instance]
    corners, normals, src, area = _subdivided(mesh, 0.05)
    expected = area * dens[src]
    counts = np.floor(expected + rng.random(len(expected))).astype(np.int64)
    sub = np.repeat(np.arange(len(counts)), counts)
    tri = src[sub]
    n = len(tri)
    b1, b2 = _barycentric(rng, counts)
    v = corners[sub]
    means = v[:, 0] * (1 - b1 - b2)[:, None] + v[:, 1] * b1[:, None] + v[:, 2] * b2[:, None]
    normal = normals[sub]
    e1 = v[:, 1] - v[:, 0]
    e1 -= normal * np.sum(e1 * normal, axis=1, keepdims=True)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normal, e1)
    ang = rng.uniform(0, np.pi, n)
    t1 = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
    t2 = np.cross(normal, t1)
    rot = np.stack([t1, t2, normal], axis=2)
    spacing = 1.0 / np.sqrt(dens[tri])
    s_tan = spacing * rng.uniform(0.75, 1.0, n)
    scales = np.stack([s_tan * rng.uniform(0.8, 1.25, n), s_tan * rng.uniform(0.8, 1.25, n),
                       np.maximum(0.08 * s_tan, 2e-4)], axis=1)
    mat_ids = mesh.material[tri]
    opacity_base = np.array([m.opacity for m in materials])[mat_ids]
    opacities = np.clip(opacity_base * rng.uniform(0.85, 1.02, n), 0.02, 0.995)
    rgb = texture.colour(means, normal, mat_ids, materials, rng, footprint=s_tan)
    instance = mesh.instance[tri].astype(np.int32)
    n_float = int(floaters * n)
    if n_float:
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        f_means = rng.uniform(lo, hi, size=(n_float, 3))
        q = rng.normal(size=(n_float, 3, 3))
        f_rot, _ = np.linalg.qr(q)
        f_rot *= np.sign(np.linalg.det(f_rot))[:, None, None]
        f_scales = rng.uniform(0.005, 0.04, size=(n_float, 3))
        means = np.concatenate([means, f_means])
        rot = np.concatenate([rot, f_rot])
        scales = np.concatenate([scales, f_scales])
        opacities = np.concatenate([opacities, rng.uniform(0.02, 0.25, n_float)])
        rgb = np.concatenate([rgb, np.clip(rng.uniform(0.3, 0.7, (n_float, 1)) + rng.normal(0, 0.03, (n_float, 3)), 0, 1)])
        instance = np.concatenate([instance, np.full(n_float, -1, dtype=np.int32)])
    return GaussianSamples(means, rot, scales, opacities, rgb, instance)


def _raycaster(mesh: Mesh):
    try:
        import open3d as o3d
    except ImportError as exc:
        raise BackendUnavailable("the synthetic site scanner needs open3d: pip install 'asbuilt-shared[scan]'") from exc
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.triangles.astype(np.uint32)))
    return scene, o3d


def scan(mesh: Mesh, materials: list[Material], texture: Texture, stations: np.ndarray, rays_per_station: int,
         rng: np.random.Generator, range_noise_m: float = 0.005, outliers: float = 0.002) -> ScanSamples:
    """Terrestrial-scanner simulation: from each station (S, 3) cast a regular azimuth x elevation grid of rays
    (elevation -60..+90 degrees), keep the first surface hit (so occluded surfaces stay empty), drop most glass
    returns, add Gaussian range noise (clipped at 3 sigma) along the ray, colour from the surface texture with a
    per-station exposure, and a small share of spurious returns (instance -1)."""
    scene, o3d = _raycaster(mesh)
    el_span = np.deg2rad(150.0)
    step = np.sqrt(2 * np.pi * el_span / rays_per_station)
    n_az, n_el = int(round(2 * np.pi / step)), int(round(el_span / step))
    az = np.arange(n_az) * (2 * np.pi / n_az)
    el = np.deg2rad(-60.0) + (np.arange(n_el) + 0.5) * (el_span / n_el)
    A, E = np.meshgrid(az, el, indexing="ij")
    dirs = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    lidar_return = np.array([m.lidar_return for m in materials])
    xyz, rgb, inst, station = [], [], [], []
    for s, origin in enumerate(np.asarray(stations, dtype=np.float64)):
        d = dirs + rng.normal(0.0, step * 0.05, dirs.shape)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rays = np.concatenate([np.broadcast_to(origin, d.shape), d], axis=1).astype(np.float32)
        ans = scene.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        hit[hit] &= rng.random(int(hit.sum())) < lidar_return[mesh.material[prim[hit]]]
        t, prim, d_hit = t[hit], prim[hit], d[hit]
        surface = origin + d_hit * t[:, None]
        noise = np.clip(rng.normal(0.0, range_noise_m, len(t)), -3 * range_noise_m, 3 * range_noise_m)
        pts = origin + d_hit * (t + noise)[:, None]
        colour = texture.colour(surface, mesh.normal[prim], mesh.material[prim], materials, rng, grain_noise=0.03,
                                footprint=0.002 + 0.0015 * t)
        colour = np.clip(colour * rng.uniform(0.9, 1.1) + rng.uniform(-0.03, 0.03, 3), 0, 1)
        xyz.append(pts)
        rgb.append(colour)
        inst.append(mesh.instance[prim].astype(np.int32))
        station.append(np.full(len(t), s, dtype=np.int32))
        n_out = int(outliers * len(t))
        if n_out:
            pick = rng.integers(0, len(t), n_out)
            frac = rng.uniform(0.2, 0.95, n_out)
            xyz.append(origin + d_hit[pick] * (t[pick] * frac)[:, None])
            rgb.append(rng.uniform(0.1, 0.6, (n_out, 3)))
            inst.append(np.full(n_out, -1, dtype=np.int32))
            station.append(np.full(n_out, s, dtype=np.int32))
    return ScanSamples(np.concatenate(xyz), (np.concatenate(rgb) * 255 + 0.5).astype(np.uint8),
                       np.concatenate(inst), np.concatenate(station))
