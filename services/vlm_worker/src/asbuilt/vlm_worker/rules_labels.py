"""Rule-based segment labelling from the 3D features of `asbuilt.core.features.segment_features`.

Each category has a fuzzy score in 0..1, a product of trapezoid memberships over site dimensions
(metres) and appearance; the label is the best-scoring category of the task's vocabulary and its
probability is calibrated so that a clear case (one category near 1, the rest near 0) gets >= 0.9
while overlapping categories (a 1.9 m plate: door or partition?) land below 0.9 and trigger a
closer look. Too weak a best score gives 'unknown'.
"""

from __future__ import annotations

import math
from typing import Any, Callable

CATEGORIES = ("door", "window", "vent", "light", "urinal", "partition", "basin", "wall", "floor", "ceiling", "pipe", "valve", "sprinkler")

SYNONYMS = {
    "door": ("door", "doors", "doorway", "door leaf"),
    "window": ("window", "windows", "glazing"),
    "vent": ("vent", "vents", "grille", "diffuser", "air vent", "air outlet", "duct outlet"),
    "light": ("light", "lights", "lamp", "luminaire", "light fixture", "ceiling light", "light panel"),
    "urinal": ("urinal", "urinals"),
    "partition": ("partition", "partitions", "cubicle wall", "toilet partition", "divider"),
    "basin": ("basin", "basins", "sink", "washbasin", "wash basin", "lavatory"),
    "wall": ("wall", "walls", "concrete wall", "masonry wall"),
    "floor": ("floor", "floors", "slab", "floor slab"),
    "ceiling": ("ceiling", "ceilings", "soffit"),
    "pipe": ("pipe", "pipes", "water pipe", "pipework", "piping"),
    "valve": ("valve", "valves", "gate valve", "ball valve"),
    "sprinkler": ("sprinkler", "sprinklers", "sprinkler head", "fire sprinkler"),
}

MIN_SCORE = 0.25
"""Below this best score the segment is 'unknown'."""
MAX_PROBABILITY = 0.97


def trap(x: float | None, a: float, b: float, c: float, d: float) -> float:
    """Trapezoid membership: 0 below a, 1 on [b, c], 0 above d, linear between."""
    if x is None or not math.isfinite(x):
        return 0.0
    if x < a or x > d:
        return 0.0
    if b <= x <= c:
        return 1.0
    if x < b:
        return (x - a) / (b - a) if b > a else 1.0
    return (d - x) / (d - c) if d > c else 1.0


def ramp(x: float | None, a: float, b: float) -> float:
    """0 below a, 1 above b, linear between."""
    return trap(x, a, b, math.inf, math.inf)


def low(x: float | None, b: float, a: float) -> float:
    """1 below b, 0 above a, linear between (a 'near zero' membership)."""
    return trap(x, -math.inf, -math.inf, b, a)


def canonical(word: str) -> str | None:
    """The category a vocabulary word names (exact synonym, then head noun), or None."""
    w = " ".join(word.strip().lower().replace("_", " ").replace("-", " ").split())
    for cat, names in SYNONYMS.items():
        if w in names:
            return cat
    head = w.split()[-1] if w else ""
    for cat, names in SYNONYMS.items():
        if head in names:
            return cat
    return None


def _get(f: dict[str, Any], key: str) -> float | None:
    v = f.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _wall_factor(f: dict[str, Any], on: float, off: float, unknown: float) -> float:
    """`on` when the segment touches a wall, `off` when walls are known and it does not, else `unknown`."""
    if "touches_wall" not in f:
        return unknown
    return on if f.get("touches_wall") else off


def _near_wall(f: dict[str, Any], b: float, a: float, unknown: float) -> float:
    """1 when the segment lies within b metres of a wall plane, 0 beyond a; `unknown` without walls."""
    if "wall_distance_m" not in f:
        return unknown
    return low(_get(f, "wall_distance_m"), b, a)


def _pipe_factor(f: dict[str, Any], on: float, off: float, unknown: float) -> float:
    if "touches_pipe" not in f:
        return unknown
    return on if f.get("touches_pipe") else off


def category_scores(f: dict[str, Any]) -> dict[str, float]:
    """Fuzzy score in 0..1 of every category for one feature dict."""
    e = list(f.get("extent") or [0.0, 0.0, 0.0]) + [0.0, 0.0, 0.0]
    e1, e2, e3 = float(e[0]), float(e[1]), float(e[2])
    normal = f.get("normal") or [0.0, 0.0, 1.0]
    nz = abs(float(normal[2]))
    is_h = ramp(nz, 0.8, 0.95)
    is_v = low(nz, 0.2, 0.4)
    flat = ramp(_get(f, "planarity"), 0.6, 0.85)
    # A partition masked with a few points of what stands beside it (a urinal's rim, the wall behind a screen's
    # edge) is still a plate: most of its points on one plane, and those flat.
    on_plane = ramp(_get(f, "plane_inlier_fraction"), 0.6, 0.75) * ramp(_get(f, "inlier_planarity"), 0.6, 0.85)
    plate = max(flat, on_plane)
    vs = _get(f, "vertical_span_m")
    hs = _get(f, "horizontal_span_m")
    hf = _get(f, "height_above_floor_m")
    top = _get(f, "top_above_floor_m")
    bc = _get(f, "below_ceiling_m")
    room_h = (top + bc) if top is not None and bc is not None else None
    ceil_gap = (room_h - hf) if room_h is not None and hf is not None else None
    hsv = f.get("color_hsv")
    sat = float(hsv[1]) if hsv else None
    val = float(hsv[2]) if hsv else None
    dark_or_grey = low(val, 0.65, 0.85) if hsv else 0.6
    white = ramp(val, 0.6, 0.8) * low(sat, 0.2, 0.4) if hsv else 0.7
    reaches_ceiling = low(bc, 0.1, 0.25)
    cyl = ramp(_get(f, "cylindricity"), 0.45, 0.7)
    radius = _get(f, "cylinder_radius_m")
    length = _get(f, "length_m")
    span_ratio = (vs / room_h) if vs is not None and room_h else None

    s: dict[str, float] = {}
    s["floor"] = is_h * flat * low(top, 0.1, 0.3) * ramp(e1, 0.2, 0.6)
    # A luminaire is a bounded panel (0.3-1.3 m by 0.15-0.7 m) flush with the ceiling with a bright, neutral
    # diffuser (scanner colour exposure varies between sites, so no tighter brightness bound holds); larger
    # bright patches and narrow strips are the ceiling itself.
    # Dark points among the segment's box (`box_dark_share`) are a grille's slots between its bars: no diffuser
    # has them, and a grille whose mask took only its bright bars is still dark between them.
    slots = _get(f, "box_dark_share")
    glowing = ramp(val, 0.75, 0.88) * low(sat, 0.15, 0.3) if hsv else 0.5
    s["light"] = (
        is_h * flat * low(ceil_gap, 0.12, 0.3) * trap(e1, 0.15, 0.3, 1.3, 1.7) * trap(e2, 0.08, 0.15, 0.7, 0.95)
        * glowing * (low(slots, 0.03, 0.08) if slots is not None else 1.0)
    )
    # A grille is a panel, square or oblong, never a bar: a dark run 3 cm across under the ceiling is a pipe.
    grille = ramp(e2, 0.04, 0.07)
    # Only a grille-sized patch under the ceiling reads its box's slots as its own (a wall patch's box may hold a
    # dark door leaf, a large ceiling patch's a whole grille beside it).
    slotted = ramp(slots, 0.04, 0.1) * low(e1, 0.6, 0.8) if slots is not None else 0.0
    vent_ceiling = (is_h * low(ceil_gap, 0.12, 0.3) * trap(e1, 0.12, 0.2, 0.8, 1.2) * max(dark_or_grey, slotted)
                    * grille)
    vent_wall = (is_v * flat * _wall_factor(f, 1.0, 0.2, 0.6) * trap(e1, 0.12, 0.2, 0.8, 1.2) * ramp(hf, 1.2, 1.8)
                 * dark_or_grey * grille)
    s["vent"] = max(vent_ceiling, vent_wall)
    full_door = (
        is_v * flat * trap(vs, 1.8, 1.95, 2.25, 2.45) * trap(hs, 0.6, 0.75, 1.1, 1.3)
        * low(hf, 0.08, 0.2) * (1.0 - reaches_ceiling)
    )
    # Part of a door: a leaf-wide plate that stands on the floor or ends at door-head height (1.95-2.25 m) from
    # below usual sill height (a higher plate ending there is a window), or a
    # 5-15 cm architrave strip against the wall, upright from the floor or across at head height. Partial
    # evidence, kept below the confident level.
    on_floor = low(hf, 0.08, 0.2)
    # A cubicle partition is a 1.5-2.05 m plate raised 0.1-0.35 m off the floor and well below the ceiling; a
    # wall reaches both. A plate with both gaps is free-standing even where it lines up with a wall plane; seen
    # whole (taller than any partial view of a leaf) it is no door, whose leaf reaches down to the floor.
    # A plate set 2-15 cm into a wall's thickness, parallel to it, is a door leaf (or a pane) whose bottom the scan
    # did not reach, never a partition standing in the room.
    set_in = trap(_get(f, "wall_setback_m"), 0.015, 0.025, 0.12, 0.18)
    free_standing = trap(hf, 0.05, 0.1, 0.35, 0.5) * ramp(bc, 0.25, 0.45) * (1.0 - set_in)
    raised_plate = free_standing * ramp(vs, 1.4, 1.6)
    at_head = trap(top, 1.85, 1.95, 2.25, 2.4)
    leaf_part = (
        is_v * flat * trap(hs, 0.6, 0.75, 1.1, 1.3) * trap(vs, 0.3, 0.5, 2.45, 2.6)
        * max(on_floor, at_head * low(hf, 0.7, 0.9)) * (1.0 - reaches_ceiling) * (1.0 - raised_plate)
    )
    against_wall = low(_get(f, "wall_distance_m"), 0.03, 0.06) if "wall_distance_m" in f else 0.5
    axis_v = f.get("axis_orientation") == "vertical"
    axis_h = f.get("axis_orientation") == "horizontal"
    jamb = (1.0 if axis_v else 0.0) * trap(hs, 0.03, 0.05, 0.15, 0.25) * ramp(vs, 0.2, 0.5) * max(on_floor, at_head)
    head = (1.0 if axis_h else 0.0) * trap(hs, 0.5, 0.7, 1.1, 1.3) * low(vs, 0.2, 0.3) * at_head
    s["door"] = max(full_door, 0.75 * leaf_part, 0.6 * against_wall * max(jamb, head))
    # Glazing sits in the wall's thickness, up to ~0.25 m behind its face and parallel to it (a patch lying on
    # the wall's face is the wall); sills from 0.3 m (living spaces) to 1.8 m (high washroom windows); a partial
    # view of a pane starts higher; mullions split panes to 0.25 m. Set into the wall, its frame, sill and reveals
    # (up to 0.25 m deep) make it less planar than a leaf, and it lies along that wall whichever wall plane (the
    # side wall of a window in a corner) is nearer.
    angle = _get(f, "wall_angle_deg")
    along_wall = 1.0 if "wall_setback_m" in f else low(angle, 25.0, 40.0) if angle is not None else 1.0
    framed = max(flat, set_in * ramp(_get(f, "planarity"), 0.5, 0.7))
    s["window"] = (
        is_v * framed * trap(hf, 0.3, 0.6, 1.85, 2.2) * trap(vs, 0.3, 0.5, 1.8, 2.2)
        * trap(hs, 0.15, 0.25, 2.5, 4.0) * _near_wall(f, 0.25, 0.4, 0.8) * (1.0 - 0.8 * reaches_ceiling) * along_wall
        * (0.3 if f.get("on_wall_plane") else 1.0)
    )
    on_wall = bool(f.get("on_wall_plane"))
    cubicle = (
        is_v * plate * trap(vs, 1.2, 1.5, 1.95, 2.1) * trap(hs, 0.3, 0.6, 3.0, 5.0)
        * trap(hf, 0.03, 0.08, 0.35, 0.5) * ramp(bc, 0.25, 0.45) * (max(0.2, free_standing) if on_wall else 1.0)
        * (1.0 - 0.8 * set_in)
    )
    # A urinal screen: a 0.8-1.1 m tall, 0.4-0.7 m deep plate mounted 0.3-0.7 m up, standing out from a wall
    # (it touches the wall without lying on its plane, or stands across it a hand's width off, its wall-side
    # edge unseen).
    across = ramp(angle, 55.0, 75.0) * _near_wall(f, 0.12, 0.2, 0.0) if angle is not None else 0.0
    across_wall = 1.0 if f.get("touches_wall") and not on_wall else (0.5 if "touches_wall" not in f else across)
    screen = (
        is_v * plate * trap(vs, 0.6, 0.75, 1.1, 1.3) * trap(hs, 0.3, 0.4, 0.7, 0.9) * trap(hf, 0.25, 0.35, 0.65, 0.8)
        * across_wall
    )
    # Part of a urinal screen (its lower or wall-side stretch unseen): a flat upright plate across a wall and within
    # a screen's depth of it, 9-90 cm deep, mounted 0.3-0.7 m up and ending by 1.45 m; no urinal bowl is flat,
    # no window reveal ends that low, a cubicle panel stands lower.
    across_near = ramp(angle, 60.0, 75.0) * _near_wall(f, 0.3, 0.45, 0.0) if angle is not None else 0.0
    screen_part = (
        is_v * flat * trap(vs, 0.4, 0.5, 1.1, 1.3) * trap(hs, 0.06, 0.09, 0.7, 0.9)
        * trap(hf, 0.25, 0.35, 0.65, 0.8) * low(top, 1.4, 1.5) * across_near * (0.0 if on_wall else 1.0)
    )
    # Seen edge-on, a cubicle panel or a urinal screen is a 2-3 cm upright bar ending at its plate's height,
    # above the floor and well below the ceiling: partition evidence, and no pipe. A bar standing a few
    # centimetres off a wall, parallel to it, is a riser on its clips: a panel's edge is either far out in the
    # room or against the wall it abuts. Seen whole and out in the room (6-12 cm clear of every wall), a panel's
    # edge (1.5-1.95 m tall, raised 0.1-0.35 m) is as sure as its face: no pipe, door or frame stands free of
    # floor, ceiling and walls over that height (an open door leaf seen edge-on stands at its wall, its foot
    # often unseen); a screen's shorter edge, and a panel's at a wall, stay partial evidence.
    upright = 1.0 if f.get("axis_orientation") == "vertical" else 0.0
    stand_off = trap(_get(f, "wall_distance_m"), 0.03, 0.045, 0.15, 0.25) if "wall_distance_m" in f else 0.0
    in_room = ramp(_get(f, "wall_distance_m"), 0.06, 0.12) if "wall_distance_m" in f else 1.0
    bar_edge = upright * low(hs, 0.04, 0.07) * ramp(bc, 0.4, 0.6) * (1.0 - stand_off)
    panel_edge = bar_edge * trap(hf, 0.05, 0.1, 0.35, 0.5) * trap(vs, 1.2, 1.5, 1.95, 2.1)
    screen_edge = bar_edge * trap(hf, 0.25, 0.35, 0.65, 0.8) * trap(vs, 0.6, 0.75, 1.1, 1.3)
    edge = max(panel_edge, screen_edge)
    s["partition"] = max(cubicle, screen, 0.7 * edge, 0.92 * panel_edge * in_room, 0.92 * screen_part)
    not_plate = low(_get(f, "planarity"), 0.85, 0.95)
    # Wall-hung sanitary ware reaches up to its depth off the wall (a urinal bowl ~0.35 m, a basin ~0.5 m), so a
    # view of its front edge alone is still near the wall.
    # A urinal is a bowl: deep off the wall and far from flat (a wall patch with a pipe in front is neither).
    bowl = ramp(e3, 0.1, 0.18) * low(_get(f, "planarity"), 0.6, 0.8)
    s["urinal"] = (
        max(_wall_factor(f, 1.0, 0.3, 0.7), _near_wall(f, 0.4, 0.6, 0.7)) * trap(hf, -0.15, -0.05, 0.7, 0.85) * trap(vs, 0.35, 0.45, 1.2, 1.35)
        * trap(e1, 0.35, 0.45, 1.2, 1.35) * bowl * white * ramp(vs / hs if vs is not None and hs else None, 0.9, 1.2)
    )
    s["basin"] = (
        max(_wall_factor(f, 1.0, 0.3, 0.7), _near_wall(f, 0.55, 0.75, 0.7)) * trap(top, 0.7, 0.78, 1.0, 1.1)
        * trap(vs, 0.03, 0.08, 0.6, 0.75) * trap(e1, 0.15, 0.3, 0.75, 0.9) * not_plate * white
        * low(vs / hs if vs is not None and hs else None, 1.3, 1.6)
    )
    slender = ramp(length / radius, 3.0, 6.0) if length is not None and radius else 0.0
    pipe_fit = cyl * trap(radius, 0.008, 0.012, 0.08, 0.15) * slender
    # The robust section circle ignores hangers, brackets and the wall behind the pipe: most points on one
    # 8-120 mm circle that the visible side covers over a wide arc.
    sec_r = _get(f, "section_radius_m")
    sec_slender = ramp(length / sec_r, 4.0, 8.0) if length is not None and sec_r else 0.0
    section = (
        ramp(_get(f, "section_inlier_fraction"), 0.4, 0.65) * ramp(_get(f, "section_arc_deg"), 60.0, 110.0)
        * trap(sec_r, 0.006, 0.01, 0.08, 0.12) * sec_slender * ramp(_get(f, "linearity"), 0.5, 0.75)
    )
    # Below the service zone under the ceiling, a slender element hugging a wall plane is as likely a door
    # frame, a reveal or a wall edge as a pipe (a pipe stands off on its clips): leave it for a closer look.
    hugs_wall = low(_get(f, "wall_distance_m"), 0.015, 0.03) * ramp(bc, 0.5, 0.8) if "wall_distance_m" in f else 0.0
    # A long run hanging in the service zone under the ceiling (pipes with their hangers, seen together) is most
    # likely pipework, but a duct or cable tray looks alike: partial evidence. It must stand out of the
    # ceiling plane (a flat strip of ceiling does not).
    service_run = (
        (1.0 if f.get("axis_orientation") == "horizontal" else 0.0) * ramp(length, 0.8, 1.2)
        * ramp(_get(f, "linearity"), 0.65, 0.8) * low(bc, 0.5, 0.7) * low(e2, 0.5, 0.7) * ramp(e3, 0.05, 0.08)
        * ramp(vs, 0.05, 0.08) * ramp(hf, 1.8, 2.1)
    )
    # A thin pipe seen from one side under 5 mm range noise: its section is a shallow noisy arc whose fitted
    # radius collapses towards the noise, but the run is still a long, very straight, narrow bar standing
    # out of the ceiling plane.
    # A pipe on its clips stands a few centimetres off the wall it runs along, where a frame or an edge lies on it:
    # there a shorter straight bar is enough.
    e_ratio = (e2 / e1) if e1 > 0 else 1.0
    thin_run = (
        ramp(_get(f, "linearity"), 0.9, 0.96) * ramp(length, 0.4 - 0.25 * stand_off, 0.8 - 0.5 * stand_off)
        * low(e2, 0.08, 0.12) * low(e_ratio, 0.06, 0.1)
        * ramp(bc, 0.025, 0.04)
    )
    # A porcelain fixture's rim is a curved white bar too: where a basin or a urinal explains the segment, the
    # generic bar weighs less.
    fixture = max(s["basin"], s["urinal"])
    # A sprinkler drop is a short upright bar hanging from the pipe above it, clear of the ceiling (a hanger
    # rises to it) and too long and straight for the head at its foot.
    drop = (
        (1.0 if axis_v else 0.0) * ramp(vs, 0.07, 0.09) * low(hs, 0.06, 0.09) * ramp(_get(f, "linearity"), 0.55, 0.65)
        * (1.0 if f.get("touches_pipe") else 0.0) * ramp(bc, 0.04, 0.08) * low(bc, 0.6, 0.9)
    )
    bar = max(max(pipe_fit, section) * ramp(length, 0.05, 0.12), 0.95 * thin_run, 0.95 * drop) * (1.0 - 0.7 * hugs_wall)
    # A very flat plate 6-10 cm wide or more, nearly all its points on one plane, is a screen or a panel, whatever
    # circle a strip of it fits: the visible arc of a pipe that wide is deeper (a pipe with its hanger rods spans as
    # wide a plane, but most of its points lie off it, on the pipe's round).
    wide_plate = (ramp(_get(f, "planarity"), 0.88, 0.95) * ramp(_get(f, "plane_inlier_fraction"), 0.85, 0.95)
                  * ramp(e2, 0.06, 0.1))
    s["pipe"] = (1.0 - edge) * (1.0 - wide_plate) * (1.0 - 0.5 * fixture) * max(bar, 0.6 * service_run)
    end_d = _get(f, "pipe_end_distance_m")
    at_end = low(end_d, 0.15, 0.3) if end_d is not None else 0.7
    not_pipe = low(_get(f, "cylindricity"), 0.7, 0.9)
    valve_size = trap(e1, 0.06, 0.1, 0.5, 0.65) if f.get("touches_pipe") else trap(e1, 0.06, 0.1, 0.3, 0.45)
    # A valve is known by the pipe it sits on (inline, the pipes end at its flanges, or on a run): without any
    # known pipe a small lump (a handle, a bracket) is not one. Its body and handle make it bulky where a piece
    # of pipe is a bar (and a lump in three dimensions, where a tee or a bend of thin pipes lies flat), and
    # several times thicker than its pipe where a clamp or a fitting barely is. It stands
    # off the wall with its pipe: points on the wall plane itself are the wall (or a window or door in it).
    bulky = ramp(e_ratio, 0.35, 0.5) * low(_get(f, "linearity"), 0.5, 0.65) * ramp(e3 / e1 if e1 > 0 else None, 0.1, 0.15)
    pipe_r = _get(f, "pipe_radius_m")
    thick = ramp(e2 / (2.0 * pipe_r), 1.6, 2.4) if pipe_r else 0.6
    off_wall = ramp(_get(f, "wall_distance_m"), 0.01, 0.03) if "wall_distance_m" in f else 1.0
    s["valve"] = valve_size * _pipe_factor(f, 1.0, 0.15, 0.3) * bulky * thick * off_wall * not_pipe * not_plate
    # A sprinkler head is a compact 3-10 cm lump at the end of its drop; the drop alone is a short bar.
    compact = low(e1 / e2 if e2 > 0 else math.inf, 2.2, 3.2)
    s["sprinkler"] = (
        trap(e1, 0.02, 0.03, 0.1, 0.16) * compact * low(bc, 0.6, 1.0) * _pipe_factor(f, 1.0, 0.2, 0.6) * at_end
        * not_pipe * not_plate
    )
    # Surfaces last: a patch of the floor, of the ceiling or on a wall plane is that surface unless a
    # specific element on it explains the patch better.
    ceiling_like = is_h * flat * low(ceil_gap, 0.1, 0.3)
    s["ceiling"] = ceiling_like * max(ramp(e2, 1.0, 1.5), ramp(e1, 0.3, 0.8) * (1.0 - 0.9 * max(s["light"], s["vent"])))
    on_wall = 1.0 if f.get("on_wall_plane") else 0.0
    full_wall = ramp(hs, 1.2, 2.0) * ramp(vs, 1.5, 2.2) * max(ramp(span_ratio, 0.7, 0.9), on_wall)
    specific = max(s["door"], s["window"], s["vent"], s["partition"], s["urinal"], s["basin"])
    wall_patch = on_wall * ramp(e1, 0.3, 0.8) * (1.0 - specific)
    s["wall"] = is_v * flat * max(full_wall, wall_patch) * (1.0 - 0.9 * free_standing * ramp(vs, 1.2, 1.5))
    return {k: float(min(1.0, max(0.0, v))) for k, v in s.items()}


def choose(scores: dict[str, float]) -> tuple[str | None, float]:
    """Best category and its calibrated probability; (None, p) when the best score is below MIN_SCORE."""
    ranked = sorted(scores.items(), key=lambda kv: kv[1], reverse=True)
    if not ranked or ranked[0][1] < MIN_SCORE:
        best = ranked[0][1] if ranked else 0.0
        return None, round(min(0.6, 1.0 - best), 3)
    s1 = ranked[0][1]
    s2 = ranked[1][1] if len(ranked) > 1 else 0.0
    p = s1 * s1 / (s1 + s2 + 1e-9)
    return ranked[0][0], round(min(MAX_PROBABILITY, p), 3)


def label_segment(
    features: dict[str, Any], vocabulary: list[str], resolve: Callable[[str], str | None] = canonical
) -> tuple[str, float, dict[str, float]]:
    """(label, probability, scores) for one segment; label is a word of `vocabulary` or 'unknown'.

    `resolve` maps a vocabulary word to a category (default: synonyms); words it cannot map are never chosen."""
    if not features:
        return "unknown", 0.0, {}
    by_cat: dict[str, str] = {}
    for word in vocabulary:
        cat = resolve(word)
        if cat is not None and cat not in by_cat:
            by_cat[cat] = word.strip().lower()
    scores = category_scores(features)
    allowed = {c: v for c, v in scores.items() if c in by_cat}
    cat, p = choose(allowed)
    if cat is None:
        return "unknown", p, scores
    return by_cat[cat], p, scores
