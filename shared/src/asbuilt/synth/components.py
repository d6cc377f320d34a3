"""Building components of the synthetic site as meshes: walls with openings, doors, windows, vents, lights,
urinals, basins, partition plates, pipes, valves and sprinkler heads; plus the scene builder that holds the
instances, materials and pipe topology (site frame: metres, z up)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .materials import Material
from .mesh import MeshBuilder

Z = np.array([0.0, 0.0, 1.0])


@dataclass
class Instance:
    """One ground-truth element: id, category, the room it belongs to (-1 for none) and extra attributes."""

    id: int
    category: str
    room: int
    attrs: dict = field(default_factory=dict)


class SceneBuilder:
    """Collects the mesh, the instance list, the materials and the pipe topology edges of a site."""

    def __init__(self, palette: dict[str, Material]) -> None:
        self.mesh = MeshBuilder()
        self.instances: list[Instance] = []
        self.topology: list[dict] = []
        self.materials: list[Material] = list(palette.values())
        self._mat = {name: i for i, name in enumerate(palette)}

    def new(self, category: str, room: int = -1, **attrs) -> int:
        """Register an instance; returns its id (ids are 0, 1, 2, ... in creation order)."""
        inst = Instance(len(self.instances), category, room, attrs)
        self.instances.append(inst)
        return inst.id

    def m(self, name: str) -> int:
        """Material id by role name."""
        return self._mat[name]

    def relate(self, a: int, b: int, relation: str, point) -> None:
        """Topology edge a -relation-> b at `point` (3,) metres."""
        self.topology.append({"a": int(a), "b": int(b), "relation": relation,
                              "point": [round(float(x), 4) for x in point]})


@dataclass(frozen=True)
class Frame:
    """Local frame of a mounting surface: point = origin + a*ea + b*eb + n*en, all e* signed world axes.

    For a wall, ea runs along the wall, eb = +z and en points from the wall face into the room."""

    origin: np.ndarray
    ea: np.ndarray
    eb: np.ndarray
    en: np.ndarray

    def at(self, a: float, b: float, n: float) -> np.ndarray:
        """World point (3,) of local coordinates."""
        return self.origin + a * self.ea + b * self.eb + n * self.en

    def box(self, sb: SceneBuilder, ar, br, nr, inst: int, mat: str, skip_local: tuple[str, ...] = ()) -> None:
        """Box spanning local ranges ar x br x nr; `skip_local` names local faces to drop ('+n', '-a', ...)."""
        corners = np.array([self.at(a, b, n) for a in ar for b in br for n in nr])
        skip = []
        for name in skip_local:
            sign = 1.0 if name[0] == "+" else -1.0
            axis = {"a": self.ea, "b": self.eb, "n": self.en}[name[1]] * sign
            k = int(np.argmax(np.abs(axis)))
            skip.append(("+" if axis[k] > 0 else "-") + "xyz"[k])
        sb.mesh.box(corners.min(0), corners.max(0), inst, sb.m(mat), skip=tuple(skip))

    def rect(self, sb: SceneBuilder, ar, br, n: float, inst: int, mat: str, facing: float = 1.0) -> None:
        """Rectangle ar x br at offset n, its normal along facing*en."""
        self.rect_axes(sb, "a", "b", ar, br, n, inst, mat, facing)

    def rect_axes(self, sb: SceneBuilder, first: str, second: str, r1, r2, fixed: float, inst: int, mat: str,
                  facing: float) -> None:
        """Rectangle spanning local axes `first` x `second` (names a, b, n) at the third axis = fixed; normal
        along facing * the third axis."""
        axes = {"a": self.ea, "b": self.eb, "n": self.en}
        third = ({"a", "b", "n"} - {first, second}).pop()
        e1, e2, e3 = axes[first], axes[second], axes[third]
        o = self.origin + r1[0] * e1 + r2[0] * e2 + fixed * e3
        u, v = (r1[1] - r1[0]) * e1, (r2[1] - r2[0]) * e2
        if np.dot(np.cross(u, v), e3 * facing) < 0:
            u, v = v, u
        sb.mesh.quad(o, u, v, inst, sb.m(mat))


@dataclass
class Wall:
    """A straight wall: interior face frame (ea along the wall, en into the room), run length, height,
    thickness, whether its far face is visible too (interior walls), and openings (a0, a1, b0, b1)."""

    frame: Frame
    length: float
    height: float
    thickness: float
    two_sided: bool
    openings: list[tuple[float, float, float, float]] = field(default_factory=list)
    id: int = -1


def _wall_face_rects(length: float, height: float, openings) -> list[tuple[tuple, tuple]]:
    rects = []
    cursor = 0.0
    for a0, a1, b0, b1 in sorted(openings):
        if a0 > cursor:
            rects.append(((cursor, a0), (0.0, height)))
        if b0 > 0:
            rects.append(((a0, a1), (0.0, b0)))
        if b1 < height:
            rects.append(((a0, a1), (b1, height)))
        cursor = a1
    if cursor < length:
        rects.append(((cursor, length), (0.0, height)))
    return rects


def build_wall(sb: SceneBuilder, wall: Wall) -> None:
    """Wall faces around its openings, and the reveals (jambs, head, sill) of each opening."""
    f, t = wall.frame, wall.thickness
    for ar, br in _wall_face_rects(wall.length, wall.height, wall.openings):
        f.rect(sb, ar, br, 0.0, wall.id, "wall", 1.0)
        if wall.two_sided:
            f.rect(sb, ar, br, -t, wall.id, "wall", -1.0)
    for a0, a1, b0, b1 in wall.openings:
        f.rect_axes(sb, "b", "n", (b0, b1), (-t, 0.0), a0, wall.id, "reveal", 1.0)
        f.rect_axes(sb, "b", "n", (b0, b1), (-t, 0.0), a1, wall.id, "reveal", -1.0)
        f.rect_axes(sb, "a", "n", (a0, a1), (-t, 0.0), b1, wall.id, "reveal", -1.0)
        if b0 > 0:
            f.rect_axes(sb, "a", "n", (a0, a1), (-t, 0.0), b0, wall.id, "reveal", 1.0)


def build_door(sb: SceneBuilder, wall: Wall, a0: float, width: float, height: float, inst: int) -> None:
    """Door leaf in an opening of `wall` starting at a0, with architraves and lever handles on visible sides."""
    f, t = wall.frame, wall.thickness
    wall.openings.append((a0, a0 + width, 0.0, height))
    mid = -t / 2 if wall.two_sided else -0.07
    leaf_n = (mid - 0.02, mid + 0.02)
    a1 = a0 + width
    f.box(sb, (a0 + 0.005, a1 - 0.005), (0.008, height - 0.005), leaf_n, inst, "door")
    sides = [(0.0, 1.0, leaf_n[1])] + ([(-t, -1.0, leaf_n[0])] if wall.two_sided else [])
    for face, s, leaf_face in sides:
        arch = 0.06
        f.box(sb, (a0 - arch, a0), (0.0, height + arch), sorted((face, face + s * 0.015)), inst, "door_frame")
        f.box(sb, (a1, a1 + arch), (0.0, height + arch), sorted((face, face + s * 0.015)), inst, "door_frame")
        f.box(sb, (a0, a1), (height, height + arch), sorted((face, face + s * 0.015)), inst, "door_frame")
        ha = a1 - 0.08
        stem = sorted((leaf_face, leaf_face + s * 0.06))
        f.box(sb, (ha - 0.01, ha + 0.01), (1.0, 1.02), stem, inst, "metal")
        f.box(sb, (ha - 0.13, ha + 0.01), (1.0, 1.022), sorted((leaf_face + s * 0.045, leaf_face + s * 0.065)),
              inst, "metal")
        f.box(sb, (ha - 0.03, ha + 0.03), (0.93, 1.09), sorted((leaf_face, leaf_face + s * 0.008)), inst, "metal")


def build_window(sb: SceneBuilder, wall: Wall, a0: float, width: float, sill: float, height: float,
                 inst: int, mullions: int) -> None:
    """Window in `wall`: frame profiles and mullions inside the opening, glass pane, interior sill board."""
    f, t = wall.frame, wall.thickness
    a1, b1 = a0 + width, sill + height
    wall.openings.append((a0, a1, sill, b1))
    g = -t * 0.55
    prof, depth = 0.05, (g - 0.035, g + 0.035)
    f.box(sb, (a0, a0 + prof), (sill, b1), depth, inst, "window_frame")
    f.box(sb, (a1 - prof, a1), (sill, b1), depth, inst, "window_frame")
    f.box(sb, (a0 + prof, a1 - prof), (sill, sill + prof), depth, inst, "window_frame")
    f.box(sb, (a0 + prof, a1 - prof), (b1 - prof, b1), depth, inst, "window_frame")
    edges = np.linspace(a0 + prof, a1 - prof, mullions + 2)
    for c in edges[1:-1]:
        f.box(sb, (c - prof / 2, c + prof / 2), (sill + prof, b1 - prof), depth, inst, "window_frame")
    f.rect(sb, (a0 + prof, a1 - prof), (sill + prof, b1 - prof), g, inst, "glass", 1.0)
    f.box(sb, (a0 - 0.05, a1 + 0.05), (sill - 0.025, sill), (-t * 0.5, 0.06), inst, "window_frame")


def build_vent_wall(sb: SceneBuilder, frame: Frame, ac: float, bc: float, w: float, h: float, inst: int,
                    slats: int) -> None:
    """Wall grille centred at (ac, bc): dark back plate, a proud frame and horizontal slats."""
    a0, a1, b0, b1 = ac - w / 2, ac + w / 2, bc - h / 2, bc + h / 2
    rim = 0.025
    frame.rect(sb, (a0 + rim, a1 - rim), (b0 + rim, b1 - rim), 0.002, inst, "vent_slot", 1.0)
    for ar, br in [((a0, a1), (b0, b0 + rim)), ((a0, a1), (b1 - rim, b1)),
                   ((a0, a0 + rim), (b0 + rim, b1 - rim)), ((a1 - rim, a1), (b0 + rim, b1 - rim))]:
        frame.box(sb, ar, br, (0.0, 0.022), inst, "vent", skip_local=("-n",))
    for b in np.linspace(b0 + rim, b1 - rim, slats + 2)[1:-1]:
        frame.box(sb, (a0 + rim, a1 - rim), (b - 0.006, b + 0.006), (0.004, 0.018), inst, "vent",
                  skip_local=("-n",))


def build_light(sb: SceneBuilder, ceiling: Frame, ac: float, bc: float, w: float, d: float, inst: int) -> None:
    """Flat ceiling luminaire centred at (ac, bc): bright diffuser inside a thin frame, 40 mm deep."""
    a0, a1, b0, b1 = ac - w / 2, ac + w / 2, bc - d / 2, bc + d / 2
    depth, rim = 0.04, 0.025
    for ar, br in [((a0, a1), (b0, b0 + rim)), ((a0, a1), (b1 - rim, b1)),
                   ((a0, a0 + rim), (b0 + rim, b1 - rim)), ((a1 - rim, a1), (b0 + rim, b1 - rim))]:
        ceiling.box(sb, ar, br, (0.0, depth), inst, "light_frame", skip_local=("-n",))
    ceiling.rect(sb, (a0 + rim, a1 - rim), (b0 + rim, b1 - rim), depth - 0.004, inst, "light", 1.0)


def _world_radii(frame: Frame, ra: float, rb: float, rn: float) -> np.ndarray:
    return np.abs(frame.ea) * ra + np.abs(frame.eb) * rb + np.abs(frame.en) * rn


def build_urinal(sb: SceneBuilder, wall: Frame, ac: float, inst: int, rim: float) -> None:
    """Wall-hung urinal at ac along the wall: porcelain bowl shell with its rim at height `rim`, back plate and
    a chrome flush pipe."""
    zc = rim - 0.3
    axis = int(np.argmax(np.abs(wall.en)))
    sb.mesh.ellipsoid(wall.at(ac, zc, 0.0), _world_radii(wall, 0.19, 0.36, 0.3), inst, sb.m("porcelain"),
                      half_axis=axis, half_sign=float(np.sign(wall.en[axis])))
    wall.box(sb, (ac - 0.2, ac + 0.2), (zc - 0.38, zc + 0.40), (0.0, 0.03), inst, "porcelain", skip_local=("-n",))
    top = zc + 0.40
    sb.mesh.cylinder(wall.at(ac, top, 0.05), wall.at(ac, top + 0.3, 0.05), 0.012, inst, sb.m("chrome"), segments=10)
    wall.box(sb, (ac - 0.04, ac + 0.04), (top + 0.3, top + 0.4), (0.0, 0.08), inst, "chrome", skip_local=("-n",))


def build_basin(sb: SceneBuilder, wall: Frame, ac: float, inst: int, top: float, w: float, d: float) -> None:
    """Wall-hung basin centred at ac: porcelain body with a rectangular bowl recessed in its top, chrome tap and
    trap."""
    a0, a1, h = ac - w / 2, ac + w / 2, 0.17
    wall.box(sb, (a0, a1), (top - h, top), (0.0, d), inst, "porcelain", skip_local=("+b", "-n"))
    ia0, ia1, in0, in1, depth = a0 + 0.06, a1 - 0.06, 0.12, d - 0.06, 0.12
    for ar, nr in [((a0, a1), (0.0, in0)), ((a0, a1), (in1, d)), ((a0, ia0), (in0, in1)), ((ia1, a1), (in0, in1))]:
        wall.rect_axes(sb, "a", "n", ar, nr, top, inst, "porcelain", 1.0)
    bb = (top - depth, top)
    wall.rect_axes(sb, "b", "n", bb, (in0, in1), ia0, inst, "porcelain", 1.0)
    wall.rect_axes(sb, "b", "n", bb, (in0, in1), ia1, inst, "porcelain", -1.0)
    wall.rect_axes(sb, "a", "b", (ia0, ia1), bb, in0, inst, "porcelain", 1.0)
    wall.rect_axes(sb, "a", "b", (ia0, ia1), bb, in1, inst, "porcelain", -1.0)
    wall.rect_axes(sb, "a", "n", (ia0, ia1), (in0, in1), top - depth, inst, "porcelain", 1.0)
    sb.mesh.cylinder(wall.at(ac, top, 0.06), wall.at(ac, top + 0.16, 0.06), 0.014, inst, sb.m("chrome"),
                     segments=10, caps=True)
    sb.mesh.cylinder(wall.at(ac, top + 0.15, 0.06), wall.at(ac, top + 0.15, 0.2), 0.01, inst, sb.m("chrome"),
                     segments=10, caps=True)
    sb.mesh.cylinder(wall.at(ac, top - h, 0.2), wall.at(ac, top - h - 0.25, 0.2), 0.02, inst, sb.m("chrome"),
                     segments=10, caps=True)
    sb.mesh.cylinder(wall.at(ac, top - h - 0.22, 0.2), wall.at(ac, top - h - 0.22, 0.0), 0.018, inst,
                     sb.m("chrome"), segments=10)


def build_plate(sb: SceneBuilder, lo, hi, inst: int) -> None:
    """Partition plate: an axis-aligned slab [lo, hi] (one side about 25 mm thick)."""
    sb.mesh.box(lo, hi, inst, sb.m("partition"))


def build_pipe(sb: SceneBuilder, p0, p1, radius: float, inst: int, *, joints=(), hangers=()) -> None:
    """Straight pipe p0 -> p1 with fitting collars at the listed joint ends (points (3,)) and supports:
    each hanger is (point on the pipe axis (3,), point on the surface it hangs from (3,))."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    sb.instances[inst].attrs["axis"] = [[round(float(x), 4) for x in p] for p in (p0, p1)]
    sb.instances[inst].attrs["radius"] = round(float(radius), 4)
    seg = 20 if radius > 0.03 else 14
    sb.mesh.cylinder(p0, p1, radius, inst, sb.m("pipe"), segments=seg)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    for j in joints:
        j = np.asarray(j, dtype=float)
        inward = axis if np.linalg.norm(j - p0) < np.linalg.norm(j - p1) else -axis
        sb.mesh.cylinder(j - inward * 0.4 * radius, j + inward * 1.6 * radius, radius * 1.22, inst, sb.m("pipe"),
                         segments=seg, caps=True)
    for on_pipe, on_surface in hangers:
        on_pipe, on_surface = np.asarray(on_pipe, dtype=float), np.asarray(on_surface, dtype=float)
        direction = (on_surface - on_pipe) / np.linalg.norm(on_surface - on_pipe)
        sb.mesh.cylinder(on_pipe + direction * radius, on_surface, 0.005, inst, sb.m("bracket"), segments=6)
        sb.mesh.cylinder(on_pipe - axis * 0.015, on_pipe + axis * 0.015, radius * 1.12, inst, sb.m("bracket"),
                         segments=seg)


def build_valve(sb: SceneBuilder, centre, axis, radius: float, inst: int, handle_up) -> None:
    """Inline valve on a pipe of `radius` along unit `axis` at `centre`: bulged body, flanges, stem and lever
    handle pointing along unit `handle_up`."""
    c, ax, up = (np.asarray(x, dtype=float) for x in (centre, axis, handle_up))
    sb.instances[inst].attrs["centre"] = [round(float(x), 4) for x in c]
    body = np.full(3, radius * 1.9)
    body[int(np.argmax(np.abs(ax)))] = radius * 2.4
    sb.mesh.ellipsoid(c, body, inst, sb.m("valve_body"), rings=8, segments=16)
    for s in (-1.0, 1.0):
        sb.mesh.cylinder(c + s * ax * radius * 2.1, c + s * ax * radius * 2.7, radius * 1.6, inst,
                         sb.m("valve_body"), segments=16, caps=True)
    stem_top = c + up * radius * 3.4
    sb.mesh.cylinder(c + up * radius * 1.5, stem_top, radius * 0.35, inst, sb.m("valve_body"), segments=10)
    lever = max(0.12, radius * 5)
    side = np.cross(up, ax)
    lo = np.minimum(stem_top, stem_top + ax * lever) - np.abs(side) * 0.012
    hi = np.maximum(stem_top, stem_top + ax * lever) + np.abs(side) * 0.012 + np.abs(up) * 0.018
    lo = lo - np.abs(ax) * 0.015
    sb.mesh.box(lo, hi, inst, sb.m("valve_handle"))


def build_sprinkler(sb: SceneBuilder, top, inst: int) -> None:
    """Pendent sprinkler head hanging below `top` (3,): brass body and frame arms, red glass bulb, deflector."""
    t = np.asarray(top, dtype=float)
    sb.instances[inst].attrs["connection"] = [round(float(x), 4) for x in t]
    sb.mesh.cylinder(t, t - Z * 0.025, 0.013, inst, sb.m("sprinkler"), segments=12, caps=True)
    for dx in (-0.011, 0.011):
        sb.mesh.cylinder(t + np.array([dx, 0, -0.025]), t + np.array([dx, 0, -0.055]), 0.003, inst,
                         sb.m("sprinkler"), segments=6)
    sb.mesh.ellipsoid(t - Z * 0.04, np.array([0.004, 0.004, 0.012]), inst, sb.m("sprinkler_bulb"), rings=6,
                      segments=8)
    sb.mesh.cylinder(t - Z * 0.055, t - Z * 0.058, 0.026, inst, sb.m("sprinkler"), segments=16, caps=True)
