"""Triangle-mesh builder for the synthetic site: boxes, quads, cylinders, ellipsoids and discs tagged per triangle
with an instance id and a material id (site frame, metres)."""

from __future__ import annotations

import numpy as np


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) perpendicular to the unit `axis` and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(np.cross(axis, helper))
    return e1, np.cross(axis, e1)


class MeshBuilder:
    """Accumulates triangles; each primitive call tags its triangles with (instance, material).

    Triangles are wound counter-clockwise seen from outside, so the face normal points outwards."""

    def __init__(self) -> None:
        self._verts: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._inst: list[np.ndarray] = []
        self._mat: list[np.ndarray] = []
        self._nv = 0

    def add(self, verts: np.ndarray, faces: np.ndarray, instance: int, material: int) -> None:
        """Append raw triangles: verts (V, 3) metres, faces (F, 3) indices into verts."""
        verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self._verts.append(verts)
        self._faces.append(faces + self._nv)
        self._inst.append(np.full(len(faces), instance, dtype=np.int32))
        self._mat.append(np.full(len(faces), material, dtype=np.int32))
        self._nv += len(verts)

    def quad(self, origin, u, v, instance: int, material: int) -> None:
        """Parallelogram origin + a*u + b*v, a, b in [0, 1]; its normal is u x v."""
        o, u, v = (np.asarray(x, dtype=np.float64) for x in (origin, u, v))
        self.add(np.stack([o, o + u, o + u + v, o + v]), [[0, 1, 2], [0, 2, 3]], instance, material)

    def box(self, lo, hi, instance: int, material: int, *, skip: tuple[str, ...] = ()) -> None:
        """Axis-aligned box [lo, hi] with outward faces; `skip` names faces to leave out ('-x', '+z', ...)."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        d = hi - lo
        ex, ey, ez = np.diag(d)
        faces = {
            "-x": (lo, ez, ey), "+x": (lo + ex, ey, ez),
            "-y": (lo, ex, ez), "+y": (lo + ey, ez, ex),
            "-z": (lo, ey, ex), "+z": (lo + ez, ex, ey),
        }
        for name, (o, a, b) in faces.items():
            if name not in skip:
                self.quad(o, a, b, instance, material)

    def cylinder(self, p0, p1, radius: float, instance: int, material: int, *, segments: int = 16,
                 caps: bool = False) -> None:
        """Cylinder of `radius` from p0 to p1 (lateral surface; flat caps when `caps`)."""
        p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
        axis = _unit(p1 - p0)
        e1, e2 = _frame(axis)
        ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        ring = radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
        verts = np.concatenate([p0 + ring, p1 + ring])
        i = np.arange(segments)
        j = (i + 1) % segments
        faces = np.concatenate([np.stack([i, j, j + segments], 1), np.stack([i, j + segments, i + segments], 1)])
        self.add(verts, faces, instance, material)
        if caps:
            self.disc(p1, axis, radius, instance, material, segments=segments)
            self.disc(p0, -axis, radius, instance, material, segments=segments)

    def disc(self, centre, normal, radius: float, instance: int, material: int, *, segments: int = 16) -> None:
        """Flat disc facing `normal`."""
        c = np.asarray(centre, dtype=np.float64)
        n = _unit(normal)
        e1, e2 = _frame(n)
        ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        rim = c + radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
        i = np.arange(segments)
        faces = np.stack([np.zeros(segments, dtype=np.int64), 1 + i, 1 + (i + 1) % segments], 1)
        self.add(np.concatenate([c[None], rim]), faces, instance, material)

    def ellipsoid(self, centre, radii, instance: int, material: int, *, half_axis: int | None = None,
                  half_sign: float = 1.0, rings: int = 10, segments: int = 20) -> None:
        """Axis-aligned ellipsoid with semi-axes `radii`; with `half_axis` only the half on the `half_sign`
        side of that axis (an open shell, e.g. a bowl against a wall)."""
        c, r = np.asarray(centre, dtype=np.float64), np.asarray(radii, dtype=np.float64)
        pole = np.zeros(3)
        pole[2 if half_axis is None else half_axis] = 1.0
        e1, e2 = _frame(pole)
        theta_max = np.pi if half_axis is None else np.pi / 2
        theta = np.linspace(0.0, theta_max, rings + 1)
        phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        th, ph = np.meshgrid(theta, phi, indexing="ij")
        dirs = (np.cos(th)[..., None] * pole * half_sign
                + np.sin(th)[..., None] * (np.cos(ph)[..., None] * e1 + np.sin(ph)[..., None] * e2))
        verts = c + dirs.reshape(-1, 3) * r
        k = np.arange(rings)[:, None] * segments
        i = np.arange(segments)[None, :]
        j = (i + 1) % segments
        a, b, cc, d = k + i, k + j, k + segments + j, k + segments + i
        faces = np.concatenate([np.stack([a, d, cc], -1).reshape(-1, 3), np.stack([a, cc, b], -1).reshape(-1, 3)])
        if half_sign < 0:
            faces = faces[:, ::-1]
        self.add(verts, faces, instance, material)

    def build(self) -> "Mesh":
        """The accumulated mesh."""
        return Mesh(
            vertices=np.concatenate(self._verts),
            triangles=np.concatenate(self._faces),
            instance=np.concatenate(self._inst),
            material=np.concatenate(self._mat),
        )


class Mesh:
    """Triangle soup: vertices (V, 3) float64 metres, triangles (T, 3) int64, instance (T,) int32,
    material (T,) int32."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, instance: np.ndarray, material: np.ndarray):
        self.vertices = vertices
        self.triangles = triangles
        self.instance = instance
        self.material = material
        tri = vertices[triangles]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(cross, axis=1)
        self.area = 0.5 * norm
        self.normal = cross / np.maximum(norm, 1e-30)[:, None]

    def instance_bounds(self, n_instances: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-instance AABB from its triangles' vertices: (lo (M, 3), hi (M, 3)); NaN for an empty instance."""
        lo = np.full((n_instances, 3), np.inf)
        hi = np.full((n_instances, 3), -np.inf)
        tri = self.vertices[self.triangles]
        inst = np.repeat(self.instance, 3)
        flat = tri.reshape(-1, 3)
        for ax in range(3):
            np.minimum.at(lo[:, ax], inst, flat[:, ax])
            np.maximum.at(hi[:, ax], inst, flat[:, ax])
        empty = ~np.isfinite(lo[:, 0])
        lo[empty] = np.nan
        hi[empty] = np.nan
        return lo, hi
