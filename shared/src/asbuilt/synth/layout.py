"""Procedural layout of a synthetic site washroom block: rooms in a row along x (washroom, lobby, second
washroom), walls with doors and windows, fixtures on realistic heights, ceiling lights and vents, and the
sprinkler / supply pipe networks with their topology (site frame: metres, z up, floor at z = 0)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import components as c
from .components import Frame, SceneBuilder, Wall
from .materials import site_palette

X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


@dataclass
class Room:
    """Interior box of a room [x0, x1] x [0, depth] x [0, height] and the ids of its surfaces."""

    id: int
    kind: str
    x0: float
    x1: float
    depth: float
    height: float
    walls: dict[str, Wall] = field(default_factory=dict)
    floor: int = -1
    ceiling: int = -1
    mirrored: bool = False
    light_cols: list[float] = field(default_factory=list)
    ceiling_items: list[tuple[float, float, float, float]] = field(default_factory=list)

    def under_ceiling_item(self, x: float, y: float, margin: float = 0.08) -> bool:
        """Whether the plan point (x, y) lies under a light or ceiling vent footprint (grown by margin)."""
        return any(a - margin <= x <= b + margin and c - margin <= y <= d + margin
                   for a, b, c, d in self.ceiling_items)

    @property
    def width(self) -> float:
        return self.x1 - self.x0


@dataclass
class Layout:
    """Everything the sampler and the writer need: the scene builder (mesh, instances, topology, materials),
    the rooms and the proposed scanner positions (S, 3) metres."""

    scene: SceneBuilder
    rooms: list[Room]
    scanners: np.ndarray


SIZES = {
    "small": {"rooms": (1, 2), "cubicles": (2, 3), "urinals": (2, 3), "basins": (2, 3), "depth": (4.4, 5.6)},
    "medium": {"rooms": (3, 3), "cubicles": (3, 5), "urinals": (2, 4), "basins": (3, 5), "depth": (5.0, 6.5)},
}


def _ri(rng: np.random.Generator, lo_hi: tuple[int, int]) -> int:
    return int(rng.integers(lo_hi[0], lo_hi[1] + 1))


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def build_layout(rng: np.random.Generator, size: str) -> Layout:
    """Lay out one site for a seeded generator and a size name ('small' or 'medium')."""
    spec = SIZES[size]
    sb = SceneBuilder(site_palette(rng))
    n_rooms = _ri(rng, spec["rooms"])
    kinds = ["washroom", "lobby", "washroom"][:n_rooms]
    height = _u(rng, 2.6, 3.2)
    depth = _u(rng, *spec["depth"])
    t_ext, t_int = _u(rng, 0.2, 0.3), _u(rng, 0.1, 0.15)
    fixtures = [
        {"cubicles": _ri(rng, spec["cubicles"]), "urinals": _ri(rng, spec["urinals"]) if i == 0 else 0,
         "basins": _ri(rng, spec["basins"]), "cub_w": _u(rng, 0.85, 1.0), "cub_d": _u(rng, 1.4, 1.6),
         "uri_pitch": _u(rng, 0.7, 0.8), "bas_pitch": _u(rng, 0.65, 0.8)} if k == "washroom" else None
        for i, k in enumerate(kinds)
    ]
    rooms: list[Room] = []
    x = 0.0
    for i, kind in enumerate(kinds):
        if kind == "washroom":
            f = fixtures[i]
            need_north = f["cubicles"] * f["cub_w"] + 0.5 + f["urinals"] * f["uri_pitch"] + 0.4
            need_south = f["basins"] * f["bas_pitch"] + 1.6
            width = max(_u(rng, 4.5, 6.5), need_north, need_south)
        else:
            width = _u(rng, 2.4, 3.4)
        rooms.append(Room(i, kind, x, x + width, depth, height, mirrored=(i == 2)))
        x += width + (t_int if i < n_rooms - 1 else 0.0)

    for room in rooms:
        room.floor = sb.new("floor", room.id)
        room.ceiling = sb.new("ceiling", room.id)
        sb.mesh.quad((room.x0, 0, 0), (0, depth, 0), (room.width, 0, 0), room.floor, sb.m("floor"))
        sb.mesh.quad((room.x0, 0, height), (room.width, 0, 0), (0, depth, 0), room.ceiling, sb.m("ceiling"))
        room.walls["south"] = Wall(Frame(np.array([room.x0, 0, 0.0]), X, Z, Y), room.width, height, t_ext, False)
        room.walls["north"] = Wall(Frame(np.array([room.x0, depth, 0.0]), X, Z, -Y), room.width, height, t_ext,
                                   False)
    rooms[0].walls["west"] = Wall(Frame(np.array([0.0, 0, 0]), Y, Z, X), depth, height, t_ext, False)
    last = rooms[-1]
    last.walls["east"] = Wall(Frame(np.array([last.x1, 0, 0.0]), Y, Z, -X), depth, height, t_ext, False)
    for a, b in zip(rooms[:-1], rooms[1:]):
        shared = Wall(Frame(np.array([a.x1, 0, 0.0]), Y, Z, -X), depth, height, t_int, True)
        a.walls["east"] = shared
        b.walls["west"] = shared
    seen: set[int] = set()
    for room in rooms:
        for side, wall in room.walls.items():
            if id(wall) not in seen:
                seen.add(id(wall))
                wall.id = sb.new("wall", room.id, side=side, two_sided=wall.two_sided,
                                 thickness=round(wall.thickness, 4))

    door_w = _u(rng, 0.86, 0.96)
    for room, fx in zip(rooms, fixtures):
        _openings(sb, rng, room, rooms, door_w, fx)
        _ceiling_items(sb, rng, room)
        if fx is not None:
            _washroom(sb, rng, room, fx)
    built: set[int] = set()
    for room in rooms:
        for wall in room.walls.values():
            if wall.id not in built:
                built.add(wall.id)
                c.build_wall(sb, wall)
    _pipes(sb, rng, rooms, fixtures)
    scanners = _scanners(rng, rooms, fixtures)
    return Layout(sb, rooms, scanners)


def _openings(sb: SceneBuilder, rng, room: Room, rooms: list[Room], door_w: float, fx) -> None:
    """Doors and windows of one room."""
    h = room.height
    door_h = _u(rng, 2.05, 2.12)
    if room.id < len(rooms) - 1:
        wall = room.walls["east"]
        a0 = _u(rng, 1.1, room.depth - 1.9 - door_w) if fx else _u(rng, 0.6, room.depth - 0.6 - door_w)
        if fx is not None:
            a0 = min(max(a0, 1.1), room.depth - fx["cub_d"] - 0.4 - door_w)
        c.build_door(sb, wall, a0, door_w, door_h, sb.new("door", room.id, wall=wall.id))
    if room.kind == "lobby" or len(rooms) == 1:
        wall = room.walls["south"] if room.kind == "lobby" else room.walls["east"]
        length = wall.length
        if room.kind == "lobby":
            a0 = _u(rng, 0.3, length - 0.3 - door_w)
        else:
            a0 = _u(rng, 1.1, max(1.15, room.depth - fx["cub_d"] - 0.4 - door_w))
        c.build_door(sb, wall, a0, door_w, door_h, sb.new("door", room.id, wall=wall.id))
    if len(rooms) == 1:
        south = room.walls["south"]
        lo = fx["basins"] * fx["bas_pitch"] + 1.6
        if south.length - 0.3 - door_w > lo:
            a0 = _u(rng, lo, south.length - 0.3 - door_w)
            c.build_door(sb, south, a0, door_w, door_h, sb.new("door", room.id, wall=south.id, role="service"))
    if room.kind == "washroom":
        side = "east" if room.mirrored else "west"
        wall = room.walls[side]
        n_win = int(rng.integers(1, 3))
        w = min(_u(rng, 0.8, 1.3), (wall.length - 0.6) / n_win - 0.4)
        wh = _u(rng, 0.55, 0.8)
        sill = min(_u(rng, 1.5, 1.7), h - 0.5 - wh)
        for a0 in np.linspace(0.3, wall.length - 0.3 - w, n_win + 2)[1:-1] if n_win == 1 else \
                np.linspace(0.5, wall.length - 0.5 - w, n_win):
            c.build_window(sb, wall, float(a0), w, sill, wh, sb.new("window", room.id, wall=wall.id),
                           int(rng.integers(0, 2)))
    else:
        wall = room.walls["north"]
        w = min(_u(rng, 1.0, 1.6), wall.length - 0.8)
        wh = _u(rng, 1.0, 1.3)
        sill = min(_u(rng, 0.85, 1.0), h - 0.5 - wh)
        c.build_window(sb, wall, (wall.length - w) / 2, w, sill, wh, sb.new("window", room.id, wall=wall.id),
                       int(rng.integers(1, 3)))


def _ceiling_items(sb: SceneBuilder, rng, room: Room) -> None:
    """Grid of lights, ceiling vents between light rows, and (washrooms) one wall grille."""
    ceiling = Frame(np.array([room.x0, 0, room.height]), X, Y, -Z)
    nx = max(1, int(round(room.width / _u(rng, 1.8, 2.4))))
    ny = max(1, int(round(room.depth / _u(rng, 1.8, 2.4))))
    square = bool(rng.random() < 0.6)
    lw, ld = (0.6, 0.6) if square else (1.2, 0.3)
    for i in range(nx):
        for j in range(ny):
            ac, bc = (i + 0.5) * room.width / nx, (j + 0.5) * room.depth / ny
            inst = sb.new("light", room.id)
            c.build_light(sb, ceiling, ac, bc, lw, ld, inst)
            room.ceiling_items.append((room.x0 + ac - lw / 2, room.x0 + ac + lw / 2, bc - ld / 2, bc + ld / 2))
        room.light_cols.append(room.x0 + (i + 0.5) * room.width / nx)
    n_vent = int(rng.integers(1, 3)) if room.kind == "washroom" else 1
    for k in range(n_vent):
        ac = (min(k, nx - 1) + 0.5) * room.width / nx
        bc = room.depth / ny if ny > 1 else room.depth * 0.85
        s = _u(rng, 0.25, 0.4)
        ac += 0.0 if nx > 1 or k == 0 else 0.7
        c.build_vent_wall(sb, ceiling, ac, bc, s, s, sb.new("vent", room.id, surface=room.ceiling),
                          int(rng.integers(3, 7)))
        room.ceiling_items.append((room.x0 + ac - s / 2, room.x0 + ac + s / 2, bc - s / 2, bc + s / 2))
    if room.kind == "washroom":
        wall = room.walls["north"]
        w, hh = _u(rng, 0.3, 0.5), _u(rng, 0.2, 0.3)
        ac = 0.6 + w / 2 if room.mirrored else room.width - 0.6 - w / 2
        c.build_vent_wall(sb, wall.frame, ac, room.height - 0.55, w, hh,
                          sb.new("vent", room.id, surface=wall.id), int(rng.integers(3, 6)))


def _washroom(sb: SceneBuilder, rng, room: Room, fx: dict) -> None:
    """Cubicles with partition plates along the north wall, urinals with screens, basins on the south wall."""
    d, cw, cd = room.depth, fx["cub_w"], fx["cub_d"]
    ph, lift, t = min(_u(rng, 1.8, 2.0), room.height - 0.75), 0.15, 0.025
    sign = -1.0 if room.mirrored else 1.0
    start = room.x1 if room.mirrored else room.x0

    def xat(a: float) -> float:
        return start + sign * a

    for i in range(fx["cubicles"]):
        xp = xat((i + 1) * cw)
        c.build_plate(sb, (xp - t / 2, d - cd, lift), (xp + t / 2, d - 0.005, lift + ph),
                      sb.new("partition", room.id, role="cubicle side"))
        xa, xb = sorted((xat(i * cw + 0.02), xat((i + 1) * cw - 0.02)))
        c.build_plate(sb, (xa, d - cd - t, lift), (xb, d - cd, lift + ph),
                      sb.new("partition", room.id, role="cubicle front"))
    north = room.walls["north"].frame
    a_first = fx["cubicles"] * cw + 0.5
    centres = [a_first + k * fx["uri_pitch"] for k in range(fx["urinals"])]
    rim = _u(rng, 0.55, 0.65)
    for k, a in enumerate(centres):
        c.build_urinal(sb, north, xat(a) - room.x0, sb.new("urinal", room.id, wall=room.walls["north"].id), rim)
        if k > 0:
            xm = xat(a - fx["uri_pitch"] / 2)
            c.build_plate(sb, (xm - t / 2, d - 0.45, 0.45), (xm + t / 2, d - 0.005, 1.35),
                          sb.new("partition", room.id, role="urinal screen"))
    south = room.walls["south"].frame
    top, bw, bd = _u(rng, 0.82, 0.88), _u(rng, 0.48, 0.58), _u(rng, 0.4, 0.48)
    for k in range(fx["basins"]):
        a = 0.8 + k * fx["bas_pitch"]
        c.build_basin(sb, south, xat(a) - room.x0, sb.new("basin", room.id, wall=room.walls["south"].id),
                      top, bw, bd)
    fx["basin_end"] = 0.8 + (fx["basins"] - 0.5) * fx["bas_pitch"]


def _pipes(sb: SceneBuilder, rng, rooms: list[Room], fixtures) -> None:
    """Sprinkler mains along the south walls (one network per room, entering walls at both ends or rising into
    the ceiling), branches with drops to sprinkler heads, inline valves, and a copper supply riser in washrooms."""
    r_main = _u(rng, 0.03, 0.055)
    r_branch = _u(rng, 0.016, 0.025)
    r_drop = min(r_branch, _u(rng, 0.015, 0.02))
    for room, fx in zip(rooms, fixtures):
        h = room.height
        zm = h - _u(rng, 0.32, 0.42)
        zb = h - _u(rng, 0.12, 0.17)
        ym = r_main + _u(rng, 0.1, 0.16)
        west, east, south = room.walls["west"], room.walls["east"], room.walls["south"]
        cols = room.light_cols
        tee_xs = [0.5 * (a + b) for a, b in zip(cols[:-1], cols[1:])] or [room.x0 + 0.7 * room.width]
        valve_x = room.x0 + _u(rng, 0.45, 0.6)
        points = [room.x0, valve_x] + tee_xs
        ends_in_ceiling = room.id == len(rooms) - 1 and len(rooms) > 1
        end_x = room.x1 - _u(rng, 0.3, 0.4) if ends_in_ceiling else room.x1
        points.append(end_x)
        valve = sb.new("valve", room.id)
        c.build_valve(sb, (valve_x, ym, zm), X, r_main, valve, Z)
        main_ids = []
        for k in range(len(points) - 1):
            xa, xb = points[k], points[k + 1]
            if k == 0:
                xb -= r_main * 2.7
            if k == 1:
                xa += r_main * 2.7
            pid = sb.new("pipe", room.id, role="main")
            p0, p1 = np.array([xa, ym, zm]), np.array([xb, ym, zm])
            last = k == len(points) - 2
            joints = ([p0] if k >= 2 else []) + ([p1] if k >= 1 and (not last or ends_in_ceiling) else [])
            n_h = max(1, int((xb - xa) / 1.2))
            hangers = [(np.array([x, ym, zm]), np.array([x, 0.0, zm]))
                       for x in np.linspace(xa, xb, n_h + 2)[1:-1]]
            c.build_pipe(sb, p0, p1, r_main, pid, joints=joints, hangers=hangers)
            sb.relate(pid, south.id, "attached_to", (0.5 * (xa + xb), 0.0, zm))
            main_ids.append(pid)
        sb.relate(main_ids[0], west.id, "terminates_at", (room.x0, ym, zm))
        sb.relate(main_ids[0], valve, "ends_with", (valve_x - r_main * 2.7, ym, zm))
        sb.relate(main_ids[1], valve, "ends_with", (valve_x + r_main * 2.7, ym, zm))
        for k in range(1, len(main_ids) - 1):
            sb.relate(main_ids[k], main_ids[k + 1], "connects", (points[k + 1], ym, zm))
        if ends_in_ceiling:
            rid = sb.new("pipe", room.id, role="riser")
            p0, p1 = np.array([end_x, ym, zm]), np.array([end_x, ym, h])
            c.build_pipe(sb, p0, p1, r_main, rid, joints=[p0])
            sb.relate(main_ids[-1], rid, "connects", p0)
            sb.relate(rid, room.ceiling, "terminates_at", p1)
            sb.relate(rid, south.id, "attached_to", (end_x, 0.0, 0.5 * (zm + h)))
        else:
            sb.relate(main_ids[-1], east.id, "terminates_at", (room.x1, ym, zm))
        for k, xt in enumerate(tee_xs):
            tee = np.array([xt, ym, zm])
            _branch(sb, rng, room, tee, main_ids[k + 1], main_ids[k + 2], r_main, r_branch, r_drop, zb)
        if fx is not None:
            _supply(sb, rng, room, fx)


def _branch(sb: SceneBuilder, rng, room: Room, tee, left: int, right: int, r_main: float, r_branch: float,
            r_drop: float, zb: float) -> None:
    """Riser from a tee on the main up to branch height, a branch line across the ceiling with 1-2 drops, each
    ending in a sprinkler head."""
    h = room.height
    top = tee + Z * (zb - tee[2])
    riser = sb.new("pipe", room.id, role="branch riser")
    c.build_pipe(sb, tee + Z * r_main, top, r_branch, riser, joints=[tee + Z * r_main, top])
    for other in (left, right):
        sb.relate(other, riser, "connects", tee)
    y_end = room.depth - _u(rng, 0.6, 1.0)
    n_drops = 2 if y_end - top[1] > 3.0 else int(rng.integers(1, 3))
    drop_ys = [y_end] if n_drops == 1 else [top[1] + 0.5 * (y_end - top[1]), y_end]
    drop_ys = [_clear_y(room, top[0], y, top[1] + 0.4) for y in drop_ys]
    if len(drop_ys) == 2 and drop_ys[1] - drop_ys[0] < 0.5:
        drop_ys = drop_ys[1:]
    start = top
    prev = riser
    drop_prev = None
    for yd in drop_ys:
        p1 = np.array([top[0], yd, zb])
        bid = sb.new("pipe", room.id, role="branch")
        n_h = max(1, int((yd - start[1]) / 1.2))
        hangers = [(np.array([top[0], y, zb]), np.array([top[0], y, h]))
                   for y in np.linspace(start[1], yd, n_h + 2)[1:-1] if not room.under_ceiling_item(top[0], y)]
        c.build_pipe(sb, start, p1, r_branch, bid, joints=[start, p1], hangers=hangers)
        sb.relate(prev, bid, "connects", start)
        if drop_prev is not None:
            sb.relate(drop_prev, bid, "connects", start)
        sb.relate(bid, room.ceiling, "attached_to", (top[0], 0.5 * (start[1] + yd), h))
        drop_len = _u(rng, 0.12, 0.22)
        did = sb.new("pipe", room.id, role="drop")
        bottom = p1 - Z * drop_len
        c.build_pipe(sb, p1, bottom, r_drop, did, joints=[p1])
        sb.relate(bid, did, "connects", p1)
        drop_prev = did
        spr = sb.new("sprinkler", room.id)
        c.build_sprinkler(sb, bottom, spr)
        sb.relate(did, spr, "ends_with", bottom)
        start, prev = p1, bid


def _clear_y(room: Room, x: float, y: float, y_min: float) -> float:
    """The plan y nearest to `y` (within y_min .. depth - 0.4) where a sprinkler at x is not under a ceiling item."""
    for step in np.arange(0.0, 1.5, 0.05):
        for cand in (y - step, y + step):
            if y_min <= cand <= room.depth - 0.4 and not room.under_ceiling_item(x, cand, 0.12):
                return float(cand)
    return float(y)


def _supply(sb: SceneBuilder, rng, room: Room, fx: dict) -> None:
    """Copper water supply: down from the ceiling along the south wall, along it below the basins, and into the
    wall; clamped to the wall."""
    r = _u(rng, 0.015, 0.02)
    ys = r + 0.04
    sign = -1.0 if room.mirrored else 1.0
    start = room.x1 if room.mirrored else room.x0
    xa = start + sign * (fx["basin_end"] + 0.45)
    xb = start + sign * 0.35
    zl = _u(rng, 0.25, 0.32)
    south = room.walls["south"]
    p_top, p_low, p_end, p_in = (np.array([xa, ys, room.height]), np.array([xa, ys, zl]), np.array([xb, ys, zl]),
                                 np.array([xb, 0.0, zl]))
    v = sb.new("pipe", room.id, role="supply riser")
    c.build_pipe(sb, p_top, p_low, r, v, joints=[p_low],
                 hangers=[(np.array([xa, ys, z]), np.array([xa, 0.0, z])) for z in (zl + 0.6, zl + 1.5)])
    hz = sb.new("pipe", room.id, role="supply")
    c.build_pipe(sb, p_low, p_end, r, hz, joints=[p_low, p_end],
                 hangers=[(np.array([x, ys, zl]), np.array([x, 0.0, zl])) for x in np.linspace(xa, xb, 4)[1:-1]])
    stub = sb.new("pipe", room.id, role="supply stub")
    c.build_pipe(sb, p_end, p_in, r, stub, joints=[p_end])
    sb.relate(v, room.ceiling, "terminates_at", p_top)
    sb.relate(v, south.id, "attached_to", (xa, 0.0, 0.5 * (zl + room.height)))
    sb.relate(v, hz, "connects", p_low)
    sb.relate(hz, south.id, "attached_to", (0.5 * (xa + xb), 0.0, zl))
    sb.relate(hz, stub, "connects", p_end)
    sb.relate(stub, south.id, "terminates_at", p_in)


def _scanners(rng, rooms: list[Room], fixtures) -> np.ndarray:
    """One to three laser-scanner stations at 1.2-1.7 m, in the open floor of each room (two in a lone room)."""
    out = []
    for room, fx in zip(rooms, fixtures):
        ylo, yhi = 1.3, room.depth - (fx["cub_d"] + 0.6 if fx else 1.0)
        per_room = 2 if len(rooms) == 1 else 1
        for k in range(per_room):
            frac = (k + 0.5) / per_room
            x = room.x0 + room.width * float(np.clip(frac + rng.uniform(-0.1, 0.1), 0.2, 0.8))
            out.append([x, _u(rng, ylo, max(ylo + 0.01, yhi)), _u(rng, 1.2, 1.7)])
    return np.asarray(out[:3], dtype=np.float64)
