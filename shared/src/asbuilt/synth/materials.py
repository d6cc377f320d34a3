"""Materials of the synthetic site: per-category palettes with per-seed variation, and the procedural texture
that turns a surface point into an RGB colour (tiles, ceiling grid, wood grain, mottling, noise)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Material:
    """How a surface looks: base RGB in 0..1, texture kind, texture period and line colour (metres, RGB),
    splat opacity, and the chance a laser return comes back from it (glass lets most pulses through)."""

    name: str
    rgb: tuple[float, float, float]
    texture: str = "plain"
    period: float = 0.3
    line_rgb: tuple[float, float, float] = (0.5, 0.5, 0.5)
    line_width: float = 0.004
    opacity: float = 0.97
    lidar_return: float = 1.0
    mottle: float = 0.03




def _jitter(rng: np.random.Generator, rgb, amount: float) -> tuple[float, float, float]:
    c = np.asarray(rgb, dtype=np.float64) * (1.0 + rng.uniform(-amount, amount)) + rng.normal(0, amount / 3, 3)
    return tuple(float(x) for x in np.clip(c, 0.0, 1.0))


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def site_palette(rng: np.random.Generator) -> dict[str, Material]:
    """One material per role for a site; seeds vary the hues and finishes within plausible ranges."""
    wall_rgb = _pick(rng, [(0.86, 0.85, 0.80), (0.80, 0.82, 0.83), (0.88, 0.84, 0.74), (0.74, 0.80, 0.78)])
    wall_tex = _pick(rng, ["tiles", "plain", "tiles"])
    floor_rgb = _pick(rng, [(0.42, 0.42, 0.43), (0.55, 0.52, 0.47), (0.30, 0.32, 0.35), (0.60, 0.58, 0.55)])
    part_rgb = _pick(rng, [(0.20, 0.36, 0.62), (0.25, 0.52, 0.36), (0.55, 0.20, 0.18), (0.36, 0.36, 0.40),
                           (0.78, 0.62, 0.30)])
    door_rgb = _pick(rng, [(0.52, 0.34, 0.20), (0.35, 0.38, 0.44), (0.62, 0.46, 0.30), (0.22, 0.30, 0.42)])
    pipe_rgb = _pick(rng, [(0.62, 0.63, 0.64), (0.72, 0.45, 0.28), (0.78, 0.78, 0.76), (0.40, 0.41, 0.43)])
    handle_rgb = _pick(rng, [(0.80, 0.10, 0.08), (0.12, 0.25, 0.70), (0.85, 0.70, 0.10)])
    tile = float(rng.choice([0.15, 0.2, 0.3]))
    return {
        "wall": Material("wall", _jitter(rng, wall_rgb, 0.04), wall_tex, tile, (0.62, 0.62, 0.60), 0.004),
        "floor": Material("floor", _jitter(rng, floor_rgb, 0.06), "tiles", float(rng.choice([0.3, 0.45, 0.6])),
                          (0.22, 0.22, 0.22), 0.005),
        "ceiling": Material("ceiling", _jitter(rng, (0.90, 0.90, 0.88), 0.02), "grid", 0.6, (0.70, 0.70, 0.70),
                            0.012),
        "reveal": Material("reveal", _jitter(rng, wall_rgb, 0.03), "plain", mottle=0.04),
        "door": Material("door", _jitter(rng, door_rgb, 0.06), "grain", 0.05, mottle=0.03),
        "door_frame": Material("door_frame", _jitter(rng, (0.30, 0.30, 0.32), 0.1), "plain"),
        "metal": Material("metal", _jitter(rng, (0.72, 0.72, 0.74), 0.04), "plain", mottle=0.05),
        "window_frame": Material("window_frame", _jitter(rng, _pick(rng, [(0.92, 0.92, 0.92), (0.55, 0.57, 0.60)]),
                                                         0.03), "plain"),
        "glass": Material("glass", _jitter(rng, (0.50, 0.62, 0.70), 0.05), "plain", opacity=0.6,
                          lidar_return=0.15, mottle=0.06),
        "vent": Material("vent", _jitter(rng, _pick(rng, [(0.82, 0.82, 0.80), (0.60, 0.62, 0.64)]), 0.03), "plain"),
        "vent_slot": Material("vent_slot", (0.10, 0.10, 0.11), "plain", mottle=0.02),
        "light": Material("light", (0.99, 0.99, 0.96), "plain", mottle=0.005),
        "light_frame": Material("light_frame", _jitter(rng, (0.84, 0.84, 0.84), 0.02), "plain"),
        "porcelain": Material("porcelain", _jitter(rng, (0.93, 0.94, 0.95), 0.015), "plain", mottle=0.015),
        "chrome": Material("chrome", (0.70, 0.72, 0.75), "plain", mottle=0.08),
        "partition": Material("partition", _jitter(rng, part_rgb, 0.05), "plain", mottle=0.02),
        "pipe": Material("pipe", _jitter(rng, pipe_rgb, 0.04), "plain", mottle=0.04),
        "bracket": Material("bracket", (0.35, 0.35, 0.36), "plain"),
        "valve_body": Material("valve_body", _jitter(rng, _pick(rng, [(0.70, 0.55, 0.22), (0.15, 0.15, 0.16)]),
                                                     0.04), "plain", mottle=0.05),
        "valve_handle": Material("valve_handle", _jitter(rng, handle_rgb, 0.05), "plain"),
        "sprinkler": Material("sprinkler", _jitter(rng, (0.80, 0.62, 0.25), 0.04), "plain", mottle=0.04),
        "sprinkler_bulb": Material("sprinkler_bulb", (0.90, 0.08, 0.06), "plain"),
    }


class Texture:
    """Procedural colour field of one site: smooth noise from random plane waves plus per-material patterns."""

    def __init__(self, rng: np.random.Generator, waves: int = 6) -> None:
        dirs = rng.normal(size=(waves, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        self._k = dirs * rng.uniform(2.0, 18.0, size=(waves, 1))
        self._phase = rng.uniform(0, 2 * np.pi, size=waves)
        self._amp = rng.uniform(0.5, 1.0, size=waves) / waves

    def noise(self, p: np.ndarray) -> np.ndarray:
        """Smooth scalar field in about -1..1 at points p (N, 3)."""
        return np.sin(p @ self._k.T + self._phase) @ self._amp * 2.0

    def colour(self, p: np.ndarray, normal: np.ndarray, material_ids: np.ndarray, materials: list[Material],
               rng: np.random.Generator, grain_noise: float = 0.015, footprint=0.0) -> np.ndarray:
        """RGB (N, 3) in 0..1 for surface points p (N, 3) with unit normals (N, 3) and material ids (N,).

        footprint: radius (m, scalar or (N,)) each sample stands for; thin lines (grout, ceiling grid) are
        blended by the share of the footprint they cover, as a reconstruction or a laser spot averages them."""
        foot = np.broadcast_to(np.asarray(footprint, dtype=np.float64), (len(p),))
        out = np.empty((len(p), 3), dtype=np.float64)
        smooth = self.noise(p)
        dominant = np.argmax(np.abs(normal), axis=1)
        for mid in np.unique(material_ids):
            sel = material_ids == mid
            m = materials[int(mid)]
            q = p[sel]
            c = np.tile(np.asarray(m.rgb), (len(q), 1)) * (1.0 + m.mottle * smooth[sel])[:, None]
            if m.texture in ("tiles", "grid"):
                ax = dominant[sel]
                a = np.where(ax == 0, q[:, 1], q[:, 0])
                b = np.where(ax == 2, q[:, 1], q[:, 2])
                da = np.abs(a / m.period - np.round(a / m.period)) * m.period
                db = np.abs(b / m.period - np.round(b / m.period)) * m.period
                fp = foot[sel]
                reach = np.maximum(m.line_width, fp)
                cover = np.where(np.minimum(da, db) < reach, m.line_width / reach, 0.0)[:, None]
                c = c * (1.0 - cover) + np.asarray(m.line_rgb) * cover
                if m.texture == "tiles":
                    tile_id = np.floor(a / m.period) * 7.31 + np.floor(b / m.period) * 3.17
                    c *= (1.0 + 0.025 * np.sin(tile_id * 12.9898))[:, None]
            elif m.texture == "grain":
                c *= (1.0 + 0.08 * np.sin(q[:, 2] * 2 * np.pi / m.period + 3.0 * smooth[sel]))[:, None]
            elif m.texture == "concrete":
                c *= (1.0 + 0.08 * smooth[sel])[:, None]
            out[sel] = c
        out += rng.normal(0.0, grain_noise, size=out.shape)
        return np.clip(out, 0.0, 1.0)
