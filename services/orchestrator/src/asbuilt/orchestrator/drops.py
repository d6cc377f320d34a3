"""Drops hanging below level pipe runs and the heads at their free lower ends, read from the scan's columns of points."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lifting import pipe_axis
from .pipes import pipe_runs
from .recut import plumb_parts


@dataclass(frozen=True)
class DropSettings:
    """Geometry of a drop column below a run (metres, scan points)."""

    run_min_points: int = 10
    """Fewest points of a run that drops are looked for under."""
    service_m: float = 0.8
    """Runs whose axis lies within this of the ceiling: the branches sprinkler drops hang from."""
    level_max_dz: float = 0.25
    """Largest vertical component of a level run's unit axis."""
    beside_m: float = 0.04
    """Seen from above, a column lies within the run's radius + this of its axis..."""
    end_m: float = 0.1
    """...and, once every run's columns within beside_m of its span are found, those of the points left beyond its
    ends up to this past them (a branch ending in a drop: the last stretch of the branch before the drop, seen from
    below behind it, can be unscanned for 5-8 cm)."""
    below_m: float = 0.015
    """A column's points lie this far under the run's lowest surface at least (its own points end there)."""
    reach_m: float = 0.45
    """Longest drop with its head, under the run's axis."""
    top_gap_m: float = 0.06
    """A column's top comes this close under the run's lowest surface (`below_m` on top): it hangs from it."""
    link_m: float = 0.05
    """Points of one column link closer than this across (a scan line's spacing on a thin pipe is 3-4 cm)..."""
    plumb_link_m: float = 0.1
    """...and closer than this one above the other (a drop seen edge-on from below leaves 5-7 cm between lines)."""
    tee_margin_m: float = 0.15
    """A drop leaving its run farther than this from both ends is a tee: the run is cut there."""
    max_width_m: float = 0.07
    """Widest column across (a head's deflector is 5 cm): a lamp or a plate below the run is no drop."""
    free_below_m: float = 0.1
    """A column's lowest point ends free: no scan point but a sprinkler instance's within this under it (a riser
    runs on to the floor). One ending on a sprinkler instance is all drop, that instance its head; one whose foot
    lies on another level run (within its radius + beside_m of its axis) is a riser from it, with no head."""
    head_m: float = 0.06
    """A pendent head's height (a head seen apart from its drop fits in it)."""
    drop_min_m: float = 0.04
    """A column's lowest point lies this far under the run's lowest surface at least: a drop is 12 cm long at least
    from its run's axis, while the body of a valve on a main hangs only 2-3 cm under the main."""
    head_min_m: float = 0.09
    """A column has a head only when its lowest point lies this far under the run's lowest surface at least (the
    shortest drop with its head)."""
    head_cut_m: float = 0.04
    """The points within this of a column's lowest point are its head: the scan lines on a thin drop lie 3-5 cm
    apart, so the line a head's height above its lowest point is as often the drop's foot as the head's top."""
    head_gap_m: float = 0.2
    """A head the scan saw apart from its drop (the stretch between unseen) lies plumb under the drop's foot within
    this: a few points (head_max_points) within beside_m of the foot seen from above, ending free themselves."""
    head_max_points: int = 6
    thin_drop_m: float = 0.03
    """Shortest drop seen above a head too thin for the VLM (one or two points) for the drop to name it."""
    small_points: int = 40
    """Instances under this many points (a piece of a drop, a head, an unnamed scrap, a drop that one mask took with
    the end of its branch and its head) give their points up."""
    min_points: int = 3
    """Fewest points of a drop or head made an instance of its own (the shape descriptors' minimum); a drop above a
    thin head (`thin_head`) is one from two points, named by its run, not by its shape."""


def drop_columns(imap, xyz: np.ndarray, ceiling_z: float, *, loose: tuple[str, ...] = ("unknown", "sprinkler", "pipe"),
                 s: DropSettings = DropSettings()) -> list[dict]:
    """Columns of scan points hanging plumb below the level pipe runs near the ceiling (height ceiling_z, metres):
    points under a run (`DropSettings`) that nobody or a small instance labelled one of `loose` holds, or that
    hang below the bottom of a level run holding them (two runs meeting at a drop each hold its side next to
    them), linked into columns no wider than a head, hanging from the run and ending free (or on a sprinkler
    instance), its lowest point drop_min_m under the run's lowest surface at least. A column two runs share goes to
    the first. Each is {run, points, drop, head} (index arrays; the head is what lies within head_cut_m of the
    lowest point, none where the column ends on a sprinkler instance or another run, does not reach head_min_m
    under the run or is too short for a head (`_too_short_for_a_head`), the drop the rest), with t, where its top
    meets the run along axis (`pipe_axis` of the run: centre, unit direction, t_min, t_max, radius), and named (it
    ends on a sprinkler). xyz (N, 3) metres, z up."""
    from scipy.spatial import cKDTree

    owner = imap.owner
    small = _small_pieces(imap, loose, s)
    runs = _level_runs(imap, xyz, s)
    bottoms = {}
    hanging = np.zeros(len(xyz), bool)
    for run, (c, d, _, _, _) in runs:
        idx = imap.points_of(run)
        dz = _over_axis(xyz[idx], c, d)
        bottoms[run] = float(np.percentile(dz, 5))
        hanging[idx[dz < bottoms[run] - s.below_m]] = True
    ok_mask = (owner < 0) | (small[np.maximum(owner, 0)] & (owner >= 0)) | hanging
    tree = cKDTree(xyz)
    taken = np.zeros(len(xyz), bool)
    heads = [i for i, inst in imap.instances.items() if inst.label == "sprinkler"]
    zones = []
    for run, (c, d, t0, t1, radius) in runs:
        if float(c[2]) < ceiling_z - s.service_m:
            continue
        h = np.array([d[0], d[1], 0.0])
        h /= max(np.linalg.norm(h), 1e-9)
        mid = c + 0.5 * (t0 + t1) * d
        half = 0.5 * (t1 - t0) + max(s.beside_m, s.end_m) + radius
        near = np.asarray(tree.query_ball_point(mid - np.array([0, 0, s.reach_m / 2]),
                                                float(np.hypot(half, s.reach_m))), int)
        if not len(near):
            continue
        p = xyz[near]
        t = (p - c) @ d
        across = np.linalg.norm((p - c - t[:, None] * d)[:, :2] - ((p - c - t[:, None] * d)[:, :2] @ h[:2])[:, None]
                                * h[:2], axis=1)
        dz = p[:, 2] - (c[2] + t * d[2])
        under = (across <= radius + s.beside_m) & (dz < bottoms[run] - s.below_m) & (dz > -s.reach_m)
        zones.append((run, (c, d, t0, t1, radius), near[under], t[under]))
    out = []
    for past_ends, (run, (c, d, t0, t1, radius), near, t) in [(p, z) for p in (False, True) for z in zones]:
        bottom = bottoms[run]
        span = ((t >= t0 - s.end_m) & (t < t0)) | ((t > t1) & (t <= t1 + s.end_m)) if past_ends else \
            (t >= t0 - s.beside_m) & (t <= t1 + s.beside_m)
        sel = span & ok_mask[near] & ~taken[near]
        cand = near[sel]
        if len(cand) < 2:
            continue
        comp = plumb_parts(xyz[cand], s.link_m, s.plumb_link_m)
        for k in np.unique(comp):
            col = cand[comp == k]
            q = xyz[col]
            top_dz = float(_over_axis(q[np.argmax(q[:, 2])][None], c, d)[0])
            if top_dz < bottom - s.below_m - s.top_gap_m or len(col) < 2:
                continue
            width = float(np.max(np.ptp(q[:, :2], axis=0)))
            if width > s.max_width_m:
                continue
            lo = q[np.argmin(q[:, 2])]
            plumb = float(np.ptp(q[:, 2])) >= max(width, s.below_m)
            apart = _head_apart(xyz, tree, lo, ok_all=ok_mask, taken=taken, s=s) if plumb else col[:0]
            if len(apart):
                col = np.concatenate([col, apart])
                q = xyz[col]
                lo = q[np.argmin(q[:, 2])]
            under = np.asarray(tree.query_ball_point(lo - np.array([0, 0, s.free_below_m / 2]),
                                                     s.free_below_m / 2 + s.beside_m), int)
            named = np.isin(owner[under[xyz[under, 2] < lo[2] - 0.01]], heads)
            depth = bottom - float(_over_axis(lo[None], c, d)[0])
            if not named.all() or depth < s.drop_min_m:
                continue
            on_run = any(_on_axis(lo, axis, s.beside_m) for other, axis in runs if other != run)
            head = col[:0] if named.any() or on_run or depth < s.head_min_m else \
                apart if len(apart) else col[q[:, 2] < lo[2] + s.head_cut_m]
            if _too_short_for_a_head(xyz, col, head, s):
                head = col[:0]
            taken[col] = True
            top = q[np.argmax(q[:, 2])]
            out.append({"run": run, "points": col, "drop": np.setdiff1d(col, head), "head": head,
                        "t": float((top - c) @ d), "axis": (c, d, t0, t1, radius), "named": bool(named.any())})
    return _one_column_a_drop(out, xyz, s)


def thin_head(xyz: np.ndarray, drop: np.ndarray, head: np.ndarray, s: DropSettings) -> bool:
    """Whether a column's head is one or two points below a drop seen over thin_drop_m (at least two points): too
    few for the VLM, named by the drop it ends. xyz (N, 3) metres; index arrays."""
    return 0 < len(head) < s.min_points and len(drop) >= 2 and float(np.ptp(xyz[drop, 2])) >= s.thin_drop_m


def _too_short_for_a_head(xyz: np.ndarray, col: np.ndarray, head: np.ndarray, s: DropSettings) -> bool:
    """Whether a column of min_points at least is all drop though head_cut_m took its lowest points: neither the head
    nor the drop above it reaches min_points and no thin head ends a drop (a drop 12-22 cm long seen as three or
    four points, its head unseen or among them)."""
    drop = np.setdiff1d(col, head)
    return (len(col) >= s.min_points and 0 < len(head) < s.min_points and len(drop) < s.min_points
            and not thin_head(xyz, drop, head, s))


def _one_column_a_drop(cols: list[dict], xyz: np.ndarray, s: DropSettings) -> list[dict]:
    """Columns that two runs meeting at a drop each found on their side of it (each run looks only as far as
    beside_m past its end) joined into the first's: their centres within beside_m seen from above; the head is both
    heads. xyz (N, 3) metres."""
    out: list[dict] = []
    for col in cols:
        plan = xyz[col["points"], :2].mean(axis=0)
        host = next((o for o in out if np.linalg.norm(xyz[o["points"], :2].mean(axis=0) - plan) <= s.beside_m), None)
        if host is None:
            out.append(col)
            continue
        pts = np.concatenate([host["points"], col["points"]])
        head = np.concatenate([host["head"], col["head"]])
        host.update(points=pts, drop=np.setdiff1d(pts, head), head=head, named=host["named"] and col["named"])
    return out


def _over_axis(p: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N,) height of (N, 3) metre points over the axis through c along unit d, each at its own place along it."""
    return p[:, 2] - (c[2] + ((p - c) @ d) * d[2])


def _on_axis(p: np.ndarray, axis: tuple, within_m: float) -> bool:
    """Whether the point p (3,) lies within a run's radius + within_m of its axis span (a `pipe_axis` tuple)."""
    c, d, t0, t1, radius = axis
    t = float(np.clip((p - c) @ d, t0, t1))
    return float(np.linalg.norm(p - c - t * d)) <= radius + within_m


def _head_apart(xyz: np.ndarray, tree, foot: np.ndarray, *, ok_all: np.ndarray, taken: np.ndarray,
                s: DropSettings) -> np.ndarray:
    """The few points of a head seen apart from its drop: those lying 1 cm to head_gap_m under the drop's foot
    (3,) and within beside_m of it seen from above, that may be given up (ok_all (N,) bool, not taken), when
    there are 1 to head_max_points of them, no other point lies among them and they fit in a head (head_m tall,
    max_width_m across); else none. Index array into xyz."""
    ball = np.asarray(tree.query_ball_point(foot - np.array([0, 0, s.head_gap_m / 2]),
                                            float(np.hypot(s.head_gap_m / 2, s.beside_m))), int)
    dz = foot[2] - xyz[ball, 2]
    plan = np.linalg.norm(xyz[ball, :2] - foot[:2], axis=1)
    below = ball[(dz > 0.01) & (dz <= s.head_gap_m) & (plan <= s.beside_m)]
    if not 1 <= len(below) <= s.head_max_points or not (ok_all[below] & ~taken[below]).all():
        return below[:0]
    if float(np.ptp(xyz[below, 2])) > s.head_m or float(np.max(np.ptp(xyz[below, :2], axis=0))) > s.max_width_m:
        return below[:0]
    return below


def _small_pieces(imap, loose: tuple[str, ...], s: DropSettings,
                  fixed: frozenset[int] = frozenset()) -> np.ndarray:
    """(next_id,) bool by instance id: a small piece that gives its points up (labelled one of `loose`, under
    small_points, not in `fixed`)."""
    owner = imap.owner
    counts = np.bincount(owner[owner >= 0], minlength=imap.next_id) if imap.next_id else np.zeros(0, int)
    small = np.zeros(max(imap.next_id, 1), bool)
    for i, inst in imap.instances.items():
        small[i] = inst.label in loose and counts[i] < s.small_points and i not in fixed
    return small


def _level_runs(imap, xyz: np.ndarray, s: DropSettings) -> list[tuple[int, tuple]]:
    """(id, `pipe_axis`) of the level pipe runs of at least run_min_points."""
    return [(i, axis) for i, _, axis in pipe_runs(imap, xyz, s.run_min_points, pipe_axis)
            if abs(float(axis[1][2])) <= s.level_max_dz]


def _plan_meeting(a: tuple, b: tuple, within_m: float) -> np.ndarray | None:
    """The plan point (2,) where the spans of two level axes (`pipe_axis` tuples) come within within_m of each
    other seen from above (the middle of their closest points), or None."""
    def seg(ax):
        c, d, t0, t1, _ = ax
        return (c + t0 * d)[:2], (c + t1 * d)[:2]

    (p0, p1), (q0, q1) = seg(a), seg(b)
    best = None
    for k in np.linspace(0.0, 1.0, 41):
        for x, (u0, u1) in ((p0 + k * (p1 - p0), (q0, q1)), (q0 + k * (q1 - q0), (p0, p1))):
            e = u1 - u0
            t = float(np.clip((x - u0) @ e / max(float(e @ e), 1e-12), 0.0, 1.0))
            y = u0 + t * e
            dist = float(np.linalg.norm(x - y))
            if best is None or dist < best[0]:
                best = (dist, 0.5 * (x + y))
    return best[1] if best is not None and best[0] <= within_m else None


def riser_columns(imap, xyz: np.ndarray, *, loose: tuple[str, ...] = ("unknown", "sprinkler", "pipe"),
                  s: DropSettings = DropSettings(), clear_m: float = 0.1, side_m: float = 0.4,
                  fixed: frozenset[int] = frozenset()) -> list[dict]:
    """Risers between two level runs one above the other, whose spans meet seen from above (a branch rising from a
    tee on the main): the scan points around their meeting point (within the upper run's radius + beside_m) from
    below_m over the lower run's top to below_m under the upper run's bottom (each measured on the run's points
    clear_m..side_m from that point), that nobody, either run or a small `loose` instance holds, when at least
    min_points of them link into one column (across that span's width, a riser seen as two scan lines either side
    of its axis; plumb_link_m one above the other: seen edge-on from below it leaves 5-6 cm between lines);
    instances in `fixed` (drops just made) keep theirs. Each is {lower, upper, points} (index array). xyz (N, 3)
    metres."""
    owner = imap.owner
    small = _small_pieces(imap, loose, s, fixed)
    runs = _level_runs(imap, xyz, s)
    taken = np.zeros(len(xyz), bool)
    out = []
    for lo_id, lo in runs:
        for up_id, up in runs:
            if up_id == lo_id or float(up[0][2]) <= float(lo[0][2]) + 2 * s.below_m:
                continue
            x = _plan_meeting(lo, up, lo[4] + up[4] + s.beside_m)
            if x is None:
                continue
            sides = []
            for rid in (lo_id, up_id):
                q = xyz[imap.points_of(rid)]
                plan = np.linalg.norm(q[:, :2] - x, axis=1)
                sides.append(q[(plan >= clear_m) & (plan <= side_m), 2])
            if not all(len(z) for z in sides):
                continue
            z0, z1 = float(np.percentile(sides[0], 98)) + s.below_m, float(np.percentile(sides[1], 2)) - s.below_m
            o = owner
            ok = (o < 0) | (o == lo_id) | (o == up_id) | (small[np.maximum(o, 0)] & (o >= 0))
            sel = (ok & ~taken & (xyz[:, 2] > z0) & (xyz[:, 2] < z1)
                   & (np.linalg.norm(xyz[:, :2] - x, axis=1) <= up[4] + s.beside_m))
            col = np.flatnonzero(sel)
            if len(col) < s.min_points:
                continue
            comp = plumb_parts(xyz[col], 2 * (up[4] + s.beside_m), s.plumb_link_m)
            k = np.bincount(comp).argmax()
            col = col[comp == k]
            if len(col) >= s.min_points:
                taken[col] = True
                out.append({"lower": lo_id, "upper": up_id, "points": col})
    return out


def end_risers(imap, xyz: np.ndarray, ceiling_z: float, *, loose: tuple[str, ...] = ("unknown",),
               s: DropSettings = DropSettings(), fixed: frozenset[int] = frozenset(),
               ceiling_gap_m: float = 0.03) -> list[dict]:
    """Risers standing on the end of a level run up to the ceiling (a main turning up through the slab at an
    elbow): the scan points plumb over a run's end (within its radius + beside_m of the end's axis point seen from
    above, up to end_m past it), from below_m over the run's top to ceiling_gap_m under the ceiling (height
    ceiling_z), that nobody or a small `loose` instance holds, where no other pipe stands in that span (a pipe
    passing the run's end, not one turning up from it), linked into a column (across that span's width, a riser
    seen as two scan lines either side of its axis; plumb_link_m one above the other) whose foot comes within
    top_gap_m of the run's top, standing taller than wide and no wider than the run; instances in `fixed` keep
    theirs. Each is {run, points} (index array). xyz (N, 3) metres."""
    from scipy.spatial import cKDTree

    owner = imap.owner
    small = _small_pieces(imap, loose, s, fixed)
    ok = (owner < 0) | (small[np.maximum(owner, 0)] & (owner >= 0))
    tree = cKDTree(xyz[:, :2])
    pipes = [i for i, inst in imap.instances.items() if inst.label == "pipe"]
    taken = np.zeros(len(xyz), bool)
    out = []
    for run, (c, d, t0, t1, radius) in _level_runs(imap, xyz, s):
        idx = imap.points_of(run)
        dz = _over_axis(xyz[idx], c, d)
        top = float(np.percentile(dz, 95))
        for t_end, sign in ((t0, -1.0), (t1, 1.0)):
            e = c + t_end * d
            h = np.array([d[0], d[1], 0.0]) * sign
            h /= max(np.linalg.norm(h), 1e-9)
            near = np.asarray(tree.query_ball_point(e[:2] + h[:2] * s.end_m / 2,
                                                    radius + s.beside_m + s.end_m / 2), int)
            if not len(near):
                continue
            p = xyz[near]
            along = (p[:, :2] - e[:2]) @ h[:2]
            across = np.linalg.norm(p[:, :2] - e[:2] - along[:, None] * h[:2], axis=1)
            inside = (along >= -(radius + s.beside_m)) & (along <= s.end_m) & (across <= radius + s.beside_m)
            cand = near[inside & (p[:, 2] > e[2] + top + s.below_m) & (p[:, 2] < ceiling_z - ceiling_gap_m)
                        & ok[near] & ~taken[near]]
            others = owner[near[inside]]
            if len(cand) < s.min_points or np.isin(others[(others >= 0) & (others != run)], pipes).any():
                continue
            span = 2 * (radius + s.beside_m)
            comp = plumb_parts(xyz[cand], span, s.plumb_link_m)
            for k in np.unique(comp):
                col = cand[comp == k]
                q = xyz[col]
                width = float(np.max(np.ptp(q[:, :2], axis=0)))
                if (len(col) < s.min_points or float(q[:, 2].min()) > e[2] + top + s.below_m + s.top_gap_m
                        or width > 2 * radius + s.beside_m or float(np.ptp(q[:, 2])) < max(width, 2 * s.below_m)):
                    continue
                taken[col] = True
                out.append({"run": run, "points": col})
    return out
