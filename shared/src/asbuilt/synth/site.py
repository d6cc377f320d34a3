"""`generate_site`: one seeded synthetic site — the splat in its own similarity frame, the laser cloud in the
metric site frame, anchor pairs and the ground-truth document."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asbuilt.core.errors import InputError
from asbuilt.core.scene import SH_C0, Splat

from . import gtformat
from .layout import SIZES, build_layout
from .materials import Texture
from .sampling import sample_gaussians, scan

CATEGORIES = ["door", "window", "vent", "light", "urinal", "partition", "basin", "wall", "floor", "ceiling",
              "pipe", "valve", "sprinkler"]
"""Every category the generator places (the default vocabulary)."""

GENERATOR = "asbuilt.synth/1"

SIZE_PARAMS = {"small": {"splat_density": 1.0, "rays": 130_000}, "medium": {"splat_density": 0.8, "rays": 280_000}}


@dataclass(frozen=True, eq=False)
class Site:
    """A generated site.

    splat: Gaussians in the splat frame; splat_instance (N,) int32 instance id per Gaussian (-1 floater);
    cloud_xyz (M, 3) float64 metres, site frame; cloud_rgb (M, 3) uint8; cloud_instance (M,) int32 (-1 none);
    splat_to_cloud (4, 4) similarity with x_cloud = scale * R @ x_splat + t; anchors {"pairs": [...]};
    gt: the gt.json document (ids run-length coded)."""

    seed: int
    size: str
    splat: Splat
    splat_instance: np.ndarray
    cloud_xyz: np.ndarray
    cloud_rgb: np.ndarray
    cloud_instance: np.ndarray
    splat_to_cloud: np.ndarray
    anchors: dict
    gt: dict


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4) w, x, y, z (w >= 0) of rotation matrices r (N, 3, 3)."""
    m = r.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([
        np.stack([1 + tr, m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]], 1),
        np.stack([m[:, 2, 1] - m[:, 1, 2], 1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], m[:, 0, 1] + m[:, 1, 0],
                  m[:, 0, 2] + m[:, 2, 0]], 1),
        np.stack([m[:, 0, 2] - m[:, 2, 0], m[:, 0, 1] + m[:, 1, 0], 1 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
                  m[:, 1, 2] + m[:, 2, 1]], 1),
        np.stack([m[:, 1, 0] - m[:, 0, 1], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1],
                  1 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2]], 1),
    ], 1)
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], 1)
    q = cand[np.arange(len(m)), np.argmax(diag, axis=1)]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def _r(v, nd: int = 4) -> list:
    return np.round(np.asarray(v, dtype=np.float64), nd).tolist()


def generate_site(seed: int, size: str = "small") -> Site:
    """Generate the site of `seed` (any int >= 0) at `size` ('small' default, 'medium'); deterministic per
    (seed, size)."""
    if size not in SIZES:
        raise InputError(f"unknown site size {size!r}; choose one of {sorted(SIZES)}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    params = SIZE_PARAMS[size]
    root = np.random.SeedSequence([int(seed), sorted(SIZES).index(size)])
    r_layout, r_tex, r_splat, r_scan, r_frame = (np.random.default_rng(s) for s in root.spawn(5))
    layout = build_layout(r_layout, size)
    sb = layout.scene
    mesh = sb.mesh.build()
    categories = [inst.category for inst in sb.instances]
    texture = Texture(r_tex)
    g = sample_gaussians(mesh, categories, sb.materials, texture, r_splat, params["splat_density"])
    cloud = scan(mesh, sb.materials, texture, layout.scanners, params["rays"] // len(layout.scanners), r_scan)

    rot = _random_rotation(r_frame)
    scale = float(np.exp(r_frame.uniform(np.log(0.3), np.log(3.0))))
    trans = r_frame.uniform(-10.0, 10.0, 3)
    m = np.eye(4)
    m[:3, :3] = scale * rot
    m[:3, 3] = trans
    means = ((g.means - trans) @ rot) / scale
    quats = matrix_to_quat(np.einsum("ji,njk->nik", rot, g.rotations))
    f_dc = (g.rgb - 0.5) / SH_C0
    splat = Splat(means=means.astype(np.float32), quats=quats.astype(np.float32),
                  scales=(g.scales / scale).astype(np.float32), opacities=g.opacities.astype(np.float32),
                  sh=f_dc[:, None, :].astype(np.float32), sh_degree=0)

    lo_all, hi_all = mesh.vertices.min(0), mesh.vertices.max(0)
    rooms = layout.rooms
    box_lo = np.array([rooms[0].x0, 0.0, 0.0])
    box_hi = np.array([rooms[-1].x1, rooms[0].depth, rooms[0].height])
    corners = np.array([[box_lo[0] if i & 1 == 0 else box_hi[0], box_lo[1] if i & 2 == 0 else box_hi[1],
                         box_lo[2] if i & 4 == 0 else box_hi[2]] for i in range(8)])
    pick = r_frame.permutation(8)[:6]
    anchor_cloud = corners[pick] + r_frame.normal(0, 0.003, (6, 3))
    anchor_splat = ((corners[pick] - trans) @ rot) / scale + r_frame.normal(0, 0.003 / scale, (6, 3))
    anchors = {"pairs": [{"splat": _r(a, 5), "cloud": _r(b, 5)} for a, b in zip(anchor_splat, anchor_cloud)]}

    lo, hi = mesh.instance_bounds(len(sb.instances))
    n_pts = np.bincount(cloud.instance[cloud.instance >= 0], minlength=len(sb.instances))
    n_gauss = np.bincount(g.instance[g.instance >= 0], minlength=len(sb.instances))
    instances = []
    for inst in sb.instances:
        entry = {"id": inst.id, "category": inst.category, "room": inst.room,
                 "aabb": {"min": _r(lo[inst.id]), "max": _r(hi[inst.id])},
                 "points": int(n_pts[inst.id]), "gaussians": int(n_gauss[inst.id])}
        if inst.attrs:
            entry["attributes"] = inst.attrs
        instances.append(entry)
    gt = {
        "format": gtformat.FORMAT,
        "version": gtformat.VERSION,
        "generator": GENERATOR,
        "seed": int(seed),
        "size": size,
        "units": "metres",
        "up": [0.0, 0.0, 1.0],
        "categories": CATEGORIES,
        "splat_to_cloud": {"scale": scale, "rotation": rot.tolist(), "translation": trans.tolist(),
                           "matrix": m.tolist()},
        "bounds": {"min": _r(lo_all), "max": _r(hi_all)},
        "rooms": [{"id": r.id, "kind": r.kind, "min": _r([r.x0, 0.0, 0.0]), "max": _r([r.x1, r.depth, r.height])}
                  for r in rooms],
        "scanners": [_r(s) for s in layout.scanners],
        "range_noise_m": 0.005,
        "instances": instances,
        "topology": sb.topology,
        "cloud_instance": gtformat.encode_ids(cloud.instance),
        "splat_instance": gtformat.encode_ids(g.instance),
    }
    return Site(seed=int(seed), size=size, splat=splat, splat_instance=g.instance, cloud_xyz=cloud.xyz,
                cloud_rgb=cloud.rgb, cloud_instance=cloud.instance, splat_to_cloud=m, anchors=anchors, gt=gt)
