"""Parts of one window, door or luminaire joined: frame members, mullions, handles, vision panels and diffuser edges
that separate masks saw as pieces of their own (labelled unknown, pipe, valve, vent, window) belong to the window,
door or luminaire whose plane and outline hold them, a window's head, sill and jambs to the window whose edges they
run along; a window gives the wall face around its opening back and takes what its opening holds."""

from __future__ import annotations

import numpy as np

from asbuilt.core.planes import ransac_plane

from .lifting import fit_plane, principal_direction
from .plates import plate_axes

PART_LABELS = {"window": ("unknown", "pipe", "valve", "window"),
               "door": ("unknown", "pipe", "valve", "vent", "window", "door"),
               "light": ("unknown", "pipe", "light")}
"""What each assembly takes in: a door takes its vision panel (labelled window) too."""

DEPTH_TOL_M = {"window": 0.06, "door": 0.06, "light": 0.03}
"""How far beyond its own points' depth a host takes parts: a window's reveals and sill are deeper than its pane,
a luminaire's frame is not."""

BESIDE_SIZE_M = {"window": (3.0, 2.4), "light": (1.4, 0.8)}
"""Hosts that also take in-plane pieces beside them (a glazing split into panes by separate masks, a diffuser's
edge strip), and the largest (width, height) in metres the host and those pieces may span together."""

BESIDE_LEVEL_M = {"window": 0.2}
"""Hosts whose pieces beside them stand level with them: how far beyond the host's own top and bottom (its outline
across the level axis, grown by grow_m) the piece's points (5th-95th percentile) may reach; panes beside a window
share its sill and head, a patch of the wall below it down to the floor is no pane."""

BESIDE_LABELS = {"window": ("unknown", "window"), "light": ("unknown", "pipe", "light")}
"""Labels of the pieces taken from beside a host (a pipe passing in front of a window is not one; a strip at the
ceiling beside a luminaire, too short to be a run, is its frame)."""


def assemble(imap, xyz: np.ndarray, host: str, *, grow_m: float = 0.05, share: float = 0.8,
             min_points: int = 10, beside_share: float = 0.6, touch_m: float = 0.05,
             weak_below: float = 0.6) -> list[tuple[int, int]]:
    """Join to every `host` instance ("window", "door" or "light", of at least min_points) the instances labelled as its
    PART_LABELS whose points lie, for at least `share` of them, within the host's depth across its plane (its own
    points' 2nd-98th percentile, grown by DEPTH_TOL_M) and inside
    its outline grown by grow_m; for hosts in BESIDE_SIZE_M also those lying beside it, for at least `beside_share`
    in its plane, touching it (within touch_m), level with it (BESIDE_LEVEL_M) and spanning together no more than
    a host can. A part with the
    host's label brings its evidence; a part labelled otherwise brings only its points (its label was the
    piece's, not the assembly's); a part labelled with a probability under `weak_below` counts as unknown (the
    label it would be reported with). xyz (N, 3) metres; returns (host id, joined id) pairs."""
    joined: list[tuple[int, int]] = []
    tol_m = DEPTH_TOL_M[host]
    hosts = sorted((i for i, inst in imap.instances.items() if inst.label == host), key=lambda i: -len(imap.points_of(i)))
    for h in hosts:
        if h not in imap.instances:
            continue
        own = xyz[imap.points_of(h)]
        if len(own) < min_points:
            continue
        c, n, axes, uv = _host_frame(own)
        lo, hi = uv.min(0) - grow_m, uv.max(0) + grow_m
        d_lo, d_hi = np.percentile((own - c) @ n, [2.0, 98.0]) + [-tol_m, tol_m]
        for o in [i for i, inst in imap.instances.items() if i != h and _named(inst, weak_below) in PART_LABELS[host]]:
            idx = imap.points_of(o)
            if not len(idx):
                continue
            rel = xyz[idx] - c
            uv = rel @ axes.T
            depth = rel @ n
            in_plane = (depth >= d_lo) & (depth <= d_hi)
            inside = in_plane & ((uv >= lo) & (uv <= hi)).all(1)
            beside_ok = host in BESIDE_SIZE_M and _named(imap.instances[o], weak_below) in BESIDE_LABELS[host]
            if inside.mean() < share and not (beside_ok and in_plane.mean() >= beside_share
                                               and _level(uv[in_plane], lo, hi, BESIDE_LEVEL_M.get(host))
                                               and _beside(xyz, imap.points_of(h), idx, uv[in_plane], lo, hi,
                                                           BESIDE_SIZE_M[host], touch_m, grow_m)):
                continue
            imap.owner[idx] = h
            if imap.instances[o].label == host:
                imap.instances[h].add_evidence(imap.instances[o].evidence)
            del imap.instances[o]
            joined.append((h, o))
    return joined


TRIM_LABELS = ("unknown", "pipe")
"""What a window takes as its trim: a head, sill or jamb board seen edge-on scans as a straight bar."""


def join_trims(imap, xyz: np.ndarray, *, beyond_m: float = 0.15, overhang_m: float = 0.1, depth_m: float = 0.25,
               width_m: float = 0.08, parallel_cos: float = 0.95, share: float = 0.9, min_points: int = 10,
               weak_below: float = 0.6) -> list[tuple[int, int]]:
    """Join to every window (of at least min_points) the bars along its edges that masks saw apart, labelled
    TRIM_LABELS: the head and the sill, level, and the jambs, plumb, which stand up to a reveal's depth behind
    the pane or a board's width in front of it. A bar counts when its axis runs along one of the window's
    in-plane axes (|cos| ≥ parallel_cos), it is no wider than width_m across that axis in the window's plane (its
    points' 5th-95th percentile: a patch of the wall below the sill is no bar), all its points lie within depth_m
    of the window's plane, and `share` of them lie within beyond_m of the window's outline edge across that axis
    (the outline of its own points' 1st-99th percentile: an incomplete window's trim lies beyond it) and along the
    outline grown by overhang_m (a pipe passing the window runs on past its sides). The bar brings its points,
    not its votes. xyz (N, 3) metres; returns (window id, joined id) pairs."""
    joined: list[tuple[int, int]] = []
    hosts = sorted((i for i, inst in imap.instances.items() if inst.label == "window"),
                   key=lambda i: -len(imap.points_of(i)))
    for h in hosts:
        own = xyz[imap.points_of(h)]
        if len(own) < min_points:
            continue
        c, n, axes, uv = _host_frame(own)
        lo, hi = np.percentile(uv, [1.0, 99.0], axis=0)
        for o in [i for i, inst in imap.instances.items() if i != h and _named(inst, weak_below) in TRIM_LABELS]:
            idx = imap.points_of(o)
            if len(idx) < 3:
                continue
            p = xyz[idx]
            if float(np.abs((p - c) @ n).max()) > depth_m:
                continue
            d = principal_direction(p)
            q = (p - c) @ axes.T
            if not any(_along_edge(q, k, lo, hi, beyond_m, overhang_m) >= share for k in (0, 1)
                       if abs(float(d @ axes[k])) >= parallel_cos
                       and float(np.subtract(*np.percentile(q[:, 1 - k], [95.0, 5.0]))) <= width_m):
                continue
            imap.owner[idx] = h
            del imap.instances[o]
            joined.append((h, o))
    return joined


def _host_frame(own: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(centre (3,), unit normal (3,), in-plane axes (2, 3), in-plane coordinates (N, 2)) of a host's (N, 3) points:
    the plane through its RANSAC inliers (2 cm), level and plumb axes for an upright host."""
    _, inl = ransac_plane(own, 0.02)
    c, n = fit_plane(own[inl]) if len(inl) >= 3 else fit_plane(own)
    rel = own - c
    axes = plate_axes(n, rel - np.outer(rel @ n, n))
    return c, n, axes, rel @ axes.T


def _along_edge(q: np.ndarray, k: int, lo: np.ndarray, hi: np.ndarray, beyond_m: float, overhang_m: float) -> float:
    """Share of in-plane points q (M, 2) that lie along the outline [lo, hi] on axis k (grown by overhang_m) and
    within beyond_m of its lower or upper edge on the other axis."""
    j = 1 - k
    along = (q[:, k] >= lo[k] - overhang_m) & (q[:, k] <= hi[k] + overhang_m)
    across = (np.abs(q[:, j] - lo[j]) <= beyond_m) | (np.abs(q[:, j] - hi[j]) <= beyond_m)
    return float((along & across).mean())


def _beside(xyz: np.ndarray, host_idx: np.ndarray, part_idx: np.ndarray, part_uv: np.ndarray, lo: np.ndarray,
            hi: np.ndarray, size_m: tuple[float, float], touch_m: float, grow_m: float) -> bool:
    """True when a part's in-plane points (uv (M, 2) in the host's plane axes, level then plumb) extend the host's
    outline [lo, hi] (grown by grow_m) to no more than size_m and some part point lies within touch_m of a host
    point."""
    from scipy.spatial import cKDTree

    if not len(part_uv):
        return False
    span = np.maximum(hi, part_uv.max(0)) - np.minimum(lo, part_uv.min(0)) - 2 * grow_m
    if span[0] > size_m[0] or span[1] > size_m[1]:
        return False
    return bool(np.isfinite(cKDTree(xyz[host_idx]).query(xyz[part_idx], k=1, distance_upper_bound=touch_m)[0]).any())


def _level(part_uv: np.ndarray, lo: np.ndarray, hi: np.ndarray, reach_m: float | None) -> bool:
    """True when a part's in-plane points (uv (M, 2), level then plumb) stay, for their 5th-95th percentile, within
    reach_m beyond the host's outline [lo, hi] across the level axis (always True when reach_m is None)."""
    if reach_m is None:
        return True
    if not len(part_uv):
        return False
    bottom, top = np.percentile(part_uv[:, 1], [5.0, 95.0])
    return bool(bottom >= lo[1] - reach_m and top <= hi[1] + reach_m)


def _named(inst, weak_below: float) -> str:
    """An instance's label, or 'unknown' when its probability is under weak_below."""
    return inst.label if inst.probability >= weak_below else "unknown"


def trim_to_opening(imap, xyz: np.ndarray, planes: np.ndarray, *, label: str = "window", face_m: float = 0.02,
                    recess_m: float = 0.04, grow_m: float = 0.03, reach_m: float = 0.1,
                    min_recessed: int = 10) -> dict[int, int]:
    """A window or a door is its opening (glazing or leaf, frame, reveals and sill, set back from the wall's face):
    the points of a `label` instance that lie on the face of the wall plane (P, 4) it sits in (within face_m)
    outside the outline of its recessed points (beyond recess_m from that face, grown by grow_m) go back to the
    nearest wall instance within reach_m, or to nobody. xyz (N, 3) metres; returns {instance id: points given
    back}."""
    from .surfaces import surface_index, to_nearest_surface

    planes = np.asarray(planes, float).reshape(-1, 4)
    walls = surface_index(imap, xyz, ("wall",))
    out: dict[int, int] = {}
    for i in [i for i, inst in imap.instances.items() if inst.label == label]:
        idx = imap.points_of(i)
        if len(idx) < 2 * min_recessed or not len(planes):
            continue
        p = xyz[idx]
        dist = np.abs(p @ planes[:, :3].T + planes[:, 3])
        k = int(np.argmin(np.median(dist, axis=0)))
        n = planes[k, :3]
        level = np.cross(n, [0.0, 0.0, 1.0])
        if np.linalg.norm(level) < 0.45:
            continue
        level /= np.linalg.norm(level)
        uv = np.stack([p @ level, p @ np.cross(n, level)], axis=1)
        recessed, face = dist[:, k] > recess_m, dist[:, k] <= face_m
        if recessed.sum() < min_recessed:
            continue
        lo = np.percentile(uv[recessed], 1.0, axis=0) - grow_m
        hi = np.percentile(uv[recessed], 99.0, axis=0) + grow_m
        back = idx[face & ~((uv >= lo) & (uv <= hi)).all(axis=1)]
        if not len(back):
            continue
        to_nearest_surface(imap, xyz, back, walls, reach_m=reach_m)
        out[i] = int(len(back))
    return out


def facing_room(walls: np.ndarray, xyz: np.ndarray, *, beyond_m: float = 0.05) -> np.ndarray:
    """The (W, 4) wall planes turned so that their normals point into the room: towards the side holding more of
    the (N, 3) metre scan points more than beyond_m off the plane (what stands behind a wall's face is only seen
    through its openings)."""
    walls = np.asarray(walls, float).reshape(-1, 4).copy()
    pts = xyz[np.isfinite(xyz).all(axis=1)]
    if len(pts) > 50000:
        pts = pts[np.random.default_rng(0).choice(len(pts), 50000, replace=False)]
    signed = pts @ walls[:, :3].T + walls[:, 3]
    flip = (signed < -beyond_m).sum(axis=0) > (signed > beyond_m).sum(axis=0)
    walls[flip] *= -1.0
    return walls


def recessed_panes(imap, xyz: np.ndarray, walls: np.ndarray, floor_z: float, ceiling_z: float, *,
                   recess_m: float = 0.04, deep_m: float = 0.3, band_m: float = 0.06,
                   depth_m: tuple[float, float] = (0.06, 0.2), link_m: float = 0.25, min_points: int = 10,
                   sill_m: float = 0.3, head_m: float = 0.1) -> list[np.ndarray]:
    """Clusters (index arrays) of the points a wall instance or nobody holds that lie recessed behind a wall face
    (W, 4, normals into the room: `facing_room`; recess_m..deep_m behind it), from sill_m above the floor to head_m
    under the ceiling, linked closer than link_m (glazing lets most pulses through: a pane seen at a slant keeps a
    point every 15-25 cm), of min_points at least, whose depth behind the face is one band (10th to 90th percentile
    within band_m, the median within depth_m): a pane set in its opening that no mask named (the end of a wall
    meeting it spreads over the wall's whole thickness; a door leaf sits 4-6 cm in). xyz (N, 3) metres."""
    from .recut import linked_groups

    held = np.isin(imap.owner, [i for i, inst in imap.instances.items() if inst.label == "wall"]) | (imap.owner < 0)
    height = (xyz[:, 2] > floor_z + sill_m) & (xyz[:, 2] < ceiling_z - head_m)
    out = []
    for w in walls:
        set_in = -(xyz @ w[:3] + w[3])
        pool = np.nonzero(held & height & (set_in > recess_m) & (set_in < deep_m))[0]
        for c in linked_groups(xyz, pool, link_m, min_points):
            p10, p50, p90 = np.percentile(set_in[c], [10.0, 50.0, 90.0])
            if p90 - p10 <= band_m and depth_m[0] <= p50 <= depth_m[1]:
                out.append(c)
    return out


def fill_opening(imap, xyz: np.ndarray, walls: np.ndarray, *, label: str = "window", recess_m: float = 0.04,
                 deep_m: float = 0.3, link_m: float = 0.15, min_points: int = 10) -> dict[int, int]:
    """A window is what its wall opening holds: the points a wall instance took that lie recessed in the wall plane
    it sits in (W, 4, normals into the room: `facing_room`; recess_m..deep_m behind the face), at the window's own
    depth across its plane (its points' 2nd-98th percentile grown by DEPTH_TOL_M), reached from its points in steps
    of at most link_m (glazing lets most pulses through, so the pane scans sparse), go to the window; the wall face
    in front of a plane set back in it (a door leaf in its frame) is no recess. xyz (N, 3) metres; returns
    {window: taken}."""
    from .recut import reached

    walls = np.asarray(walls, float).reshape(-1, 4)
    surface = [i for i, inst in imap.instances.items() if inst.label == "wall"]
    out: dict[int, int] = {}
    if not len(walls) or not surface:
        return out
    for h in [i for i, inst in imap.instances.items() if inst.label == label]:
        idx = imap.points_of(h)
        if len(idx) < min_points:
            continue
        own = xyz[idx]
        k = int(np.argmin(np.median(np.abs(own @ walls[:, :3].T + walls[:, 3]), axis=0)))
        c, n, _, _ = _host_frame(own)
        d_lo, d_hi = np.percentile((own - c) @ n, [2.0, 98.0]) + [-DEPTH_TOL_M[label], DEPTH_TOL_M[label]]
        pool = np.nonzero(np.isin(imap.owner, surface))[0]
        depth = (xyz[pool] - c) @ n
        set_in = -(xyz[pool] @ walls[k, :3] + walls[k, 3])
        pool = pool[(depth >= d_lo) & (depth <= d_hi) & (set_in > recess_m) & (set_in < deep_m)]
        if not len(pool):
            continue
        taken = reached(xyz[pool], own, link_m)
        if taken.any():
            imap.owner[pool[taken]] = h
            out[h] = int(taken.sum())
    return out


def standing_windows(imap, xyz: np.ndarray, floor_z: float, ceiling_z: float, *, low_m: float = 0.1,
                     head_gap_m: float = 0.3, min_points: int = 30) -> list[np.ndarray]:
    """The points (index arrays) of every window of min_points at least that stands on the floor (its 1st
    percentile of height within low_m of floor_z) and ends below the ceiling (its 99th more than head_gap_m under
    ceiling_z): no sill sits on the floor, so it is a glazed door labelled from its panel (a glazed wall reaching
    the ceiling is left alone). xyz (N, 3) metres."""
    out = []
    for i, inst in imap.instances.items():
        if inst.label != "window":
            continue
        idx = imap.points_of(i)
        if len(idx) < min_points:
            continue
        lo, hi = np.percentile(xyz[idx, 2], [1.0, 99.0])
        if lo < floor_z + low_m and hi < ceiling_z - head_gap_m:
            out.append(idx)
    return out
