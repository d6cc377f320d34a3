"""Pipe instances re-cut as an as-built model counts them: straight joint-to-joint runs, strips of one wide pipe
joined, runs cut at tees and at thinly scanned branches, stripes of a surface given back to it."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .lifting import AIM_M, aims_at, fit_axis, pipe_axis
from .recut import connected_parts, plane_distance, plumb_parts, recut_instances
from .surfaces import free_off_plane
from .walls import wall_crossings, wall_planes, wall_sides


@dataclass(frozen=True)
class RunSettings:
    """Thresholds of the straight-run decomposition (metres unless said)."""

    tol_m: float = 0.04
    """Largest distance of a run's point from its axis: pipe radius plus scan noise."""
    min_points: int = 5
    min_length_m: float = 0.1
    gap_m: float = 0.3
    """A run is contiguous along its axis: a larger gap between consecutive points ends it (a far pipe's scan
    lines can lie 20 cm apart)."""
    max_runs: int = 80
    max_misses: int = 5
    """Best lines shorter than min_length_m (a clamp, a hanger) set aside before the search gives up: a drop
    or a branch may still be left after them."""
    bend_deg: float = 30.0
    """Runs meeting at a smaller angle are one straight run, not a bend."""
    iterations: int = 200
    attach_m: float = 0.15
    """Leftover points (fittings, collars, clamps) within this of a run join it."""
    surface_m: float = 0.02
    """A run whose points lie this close (median) to a wall, floor or ceiling plane is a stripe of that surface."""
    parallel_deg: float = 10.0
    max_radius_m: float = 0.13
    strip_share: float = 0.7
    arc_gap_deg: float = 35.0
    """Parallel runs whose points lie together on one circle of radius tol_m..max_radius_m (this share of them in
    its band, no empty stretch of its seen side over arc_gap_deg) are strips of one wide pipe."""


def _line_members(p: np.ndarray, c: np.ndarray, d: np.ndarray, s: RunSettings) -> np.ndarray:
    """Indices of the largest contiguous stretch of (N, 3) points within tol of the line c + t·d."""
    rel = p - c
    t = rel @ d
    near = np.nonzero(np.linalg.norm(rel - t[:, None] * d, axis=1) <= s.tol_m)[0]
    if len(near) < s.min_points:
        return near[:0]
    order = near[np.argsort(t[near])]
    ts = t[order]
    breaks = np.nonzero(np.diff(ts) > s.gap_m)[0] + 1
    pieces = np.split(order, breaks)
    return max(pieces, key=len)


def straight_runs(points: np.ndarray, s: RunSettings = RunSettings(), *, seed: int = 0) -> list[np.ndarray]:
    """Straight, thin, contiguous runs in (N, 3) metre points by sequential RANSAC on lines; each run an index array.

    A run has at least s.min_points points, is at least s.min_length_m long, and its points lie within s.tol_m
    of its axis (refitted by PCA twice after the sample)."""
    rng = np.random.default_rng(seed)
    left = np.arange(len(points))
    runs: list[np.ndarray] = []
    misses = 0
    while len(left) >= s.min_points and len(runs) < s.max_runs and misses <= s.max_misses:
        p = points[left]
        best = left[:0]
        for _ in range(s.iterations):
            i, j = rng.choice(len(p), 2, replace=False)
            d = p[j] - p[i]
            n = float(np.linalg.norm(d))
            if n < s.min_length_m / 2:
                continue
            members = _line_members(p, p[i], d / n, s)
            if len(members) > len(best):
                best = members
        for _ in range(2):
            if len(best) < s.min_points:
                break
            c, d = fit_axis(p[best])
            best = _line_members(p, c, d, s)
        if len(best) < s.min_points:
            break
        c, d = fit_axis(p[best])
        t = (p[best] - c) @ d
        if float(t.max() - t.min()) < s.min_length_m:
            misses += 1
        else:
            runs.append(left[best])
        left = np.delete(left, best)
    return runs


def _section_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) spanning the plane normal to the unit direction d."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(d, a)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _cross_section(points: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N, 2) coordinates of (N, 3) points in the plane normal to the unit direction d."""
    u, v = _section_basis(d)
    return np.column_stack([points @ u, points @ v])


def join_strips(points: np.ndarray, runs: list[np.ndarray], s: RunSettings) -> list[np.ndarray]:
    """Runs that are strips of one pipe wider than the line tolerance joined into one. Largest first, each run is
    fitted together with the runs parallel to it (within s.parallel_deg), overlapping it along its axis over half
    the shorter one and within two radii: one robust cross-section circle of radius above s.tol_m and at most
    s.max_radius_m. The runs with s.strip_share of their points within its band join, when the seen side of the
    circle has no empty stretch over s.arc_gap_deg (two pipes side by side leave one between them). Fitting the
    whole group at once finds the circle that two strips alone leave open. (N, 3) metre points; runs are index
    arrays into them."""
    from asbuilt.core.features import robust_circle

    runs = list(runs)
    cos_par = np.cos(np.deg2rad(s.parallel_deg))
    changed = True
    while changed:
        changed = False
        axes = []
        for r in runs:
            c, d = fit_axis(points[r])
            t = (points[r] - c) @ d
            axes.append((c, d, float(t.min()), float(t.max())))
        for a in sorted(range(len(runs)), key=lambda k: -len(runs[k])):
            group = [a] + [b for b in range(len(runs)) if b != a and _beside_run(points[runs[b]], axes[a], axes[b][1],
                                                                                  cos_par, 2.0 * s.max_radius_m)]
            if len(group) < 2:
                continue
            da = axes[a][1]
            uv = _cross_section(points[np.concatenate([runs[k] for k in group])], da)
            fit = robust_circle(uv, s.max_radius_m)
            if fit is None or fit[1] <= s.tol_m:
                continue
            centre, _, inl = fit
            bounds = np.cumsum([0] + [len(runs[k]) for k in group])
            members = [q for q in range(len(group)) if inl[bounds[q]:bounds[q + 1]].mean() >= s.strip_share]
            if 0 not in members or len(members) < 2:
                continue
            sel = np.concatenate([np.arange(bounds[q], bounds[q + 1]) for q in members])
            sel = sel[inl[sel]]
            ang = np.sort(np.arctan2(uv[sel, 1] - centre[1], uv[sel, 0] - centre[0]))
            gaps = np.sort(np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi])))
            if len(gaps) < 2 or gaps[-2] > np.deg2rad(s.arc_gap_deg):
                continue
            joined = {group[q] for q in members}
            runs = [r for k, r in enumerate(runs) if k not in joined] + [np.concatenate([runs[k] for k in sorted(joined)])]
            changed = True
            break
    return runs


def _beside_run(p: np.ndarray, axis: tuple[np.ndarray, np.ndarray, float, float], d: np.ndarray, cos_par: float,
                reach_m: float) -> bool:
    """Whether a run of (M, 3) points with direction d lies along the run `axis` (centre, direction, t0, t1):
    parallel (|cos| at least cos_par), its centre within reach_m of that axis and overlapping it over half the
    shorter of the two."""
    c, da, a0, a1 = axis
    if abs(float(da @ d)) < cos_par:
        return False
    rel = p.mean(axis=0) - c
    if float(np.linalg.norm(rel - (rel @ da) * da)) > reach_m:
        return False
    tb = (p - c) @ da
    overlap = min(a1, float(tb.max())) - max(a0, float(tb.min()))
    return overlap >= 0.5 * min(a1 - a0, float(tb.max() - tb.min()))


def cut_at_tees(points: np.ndarray, runs: list[np.ndarray], s: RunSettings) -> list[np.ndarray]:
    """Runs cut where another, non-parallel run ends beside them mid-way and points at them (its axis within
    s.tol_m + `AIM_M` of theirs: a tee): a pipe segment goes from joint to joint. (N, 3) metre points; runs are
    index arrays into them."""
    axes = []
    for r in runs:
        c, d = fit_axis(points[r])
        t = (points[r] - c) @ d
        axes.append((c, d, t))
    cos_bend = np.cos(np.deg2rad(s.bend_deg))
    out = []
    for k, r in enumerate(runs):
        c, d, t = axes[k]
        cuts = []
        for j, (cj, dj, tj) in enumerate(axes):
            if j == k or abs(float(d @ dj)) >= cos_bend:
                continue
            if not aims_at(cj, dj, c, d, s.tol_m + AIM_M):
                continue
            for end in (cj + tj.min() * dj, cj + tj.max() * dj):
                u = float((end - c) @ d)
                if np.linalg.norm(end - c - u * d) <= s.tol_m + s.gap_m and t.min() + s.gap_m < u < t.max() - s.gap_m:
                    cuts.append(u)
        piece = np.searchsorted(np.sort(cuts), t)
        out.extend(r[piece == q] for q in np.unique(piece))
    return out


def _level_axis(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float, float] | None:
    """`pipe_axis` of a level run's (N, 3) metre points; None when the run is not level (its axis over 0.3 off
    horizontal)."""
    axis = pipe_axis(p)
    return axis if abs(float(axis[1][2])) <= 0.3 else None


def _hangs_below(p: np.ndarray, level: list, *, min_drop_m: float = 0.05, max_width_m: float = 0.06,
                 reach_m: float = 0.06) -> int | None:
    """Index into `level` (`_level_axis` tuples) of the run that (N, 3) metre points hang from as a drop: they
    fall at least min_drop_m plumb, no wider than max_width_m across, all below the run's axis with their top
    within its radius + reach_m of it (a hanger rises from its pipe, a drop hangs down to its head); else None."""
    lo, hi = np.percentile(p, [5.0, 95.0], axis=0)
    if float(p[:, 2].max() - p[:, 2].min()) < min_drop_m or float(np.max(hi[:2] - lo[:2])) > max_width_m:
        return None
    top = p[np.argmax(p[:, 2])]
    for k, (c, d, t0, t1, radius) in enumerate(level):
        u = float((top - c) @ d)
        on = c + u * d
        if (t0 - reach_m <= u <= t1 + reach_m and float(np.linalg.norm(top[:2] - on[:2])) <= radius + reach_m
                and float(on[2]) - radius - reach_m <= float(top[2]) < float(on[2])):
            return k
    return None


def hanging_bars(points: np.ndarray, runs: list[np.ndarray], s: RunSettings, *, link_m: float = 0.05) -> list[np.ndarray]:
    """Drops too short to be runs of their own once their top went to the run they hang from: clusters of the
    points in no run (linked closer than link_m, at least s.min_points) that hang below a level run
    (`_hangs_below`). (N, 3) metre points, z up; runs are index arrays into them; returns the bars likewise."""
    taken = np.zeros(len(points), bool)
    for r in runs:
        taken[r] = True
    rest = np.nonzero(~taken)[0]
    level = [a for a in (_level_axis(points[r]) for r in runs) if a is not None]
    if len(rest) < s.min_points or not level:
        return []
    parts = connected_parts(points[rest], link_m)
    return [rest[parts == k] for k, n in zip(*np.unique(parts, return_counts=True))
            if n >= s.min_points and _hangs_below(points[rest[parts == k]], level) is not None]


def free_drops(imap, xyz: np.ndarray, planes: np.ndarray, *, off_m: float = 0.02, link_m: float = 0.05,
               min_points: int = 5, min_run_points: int = 20, head_m: float = 0.06) -> list[dict]:
    """Drops no mask covered: clusters of the scan points no instance owns (off the site's planes (P, 4) by more
    than off_m, linked closer than link_m, at least min_points) that hang below a level pipe run of at least
    min_run_points (`_hangs_below`) become pipe instances with that run's evidence, as a branch cut off a run
    does. Their lowest head_m stays free for the head a later view may name, unless the drop above it would
    keep fewer than min_points. xyz (N, 3) metres, z up; returns {"instance", "from", "points"} per drop."""
    free = free_off_plane(imap, xyz, planes, off_m)
    runs, level = [], []
    for inst in imap.instances.values():
        idx = imap.points_of(inst.id)
        if inst.label == "pipe" and len(idx) >= min_run_points:
            axis = _level_axis(xyz[idx])
            if axis is not None:
                runs.append(inst.id)
                level.append(axis)
    if len(free) < min_points or not level:
        return []
    parts = connected_parts(xyz[free], link_m)
    out = []
    for k, n in zip(*np.unique(parts, return_counts=True)):
        if n < min_points:
            continue
        q = free[parts == k]
        host = _hangs_below(xyz[q], level)
        if host is None:
            continue
        z = xyz[q, 2]
        above = z >= z.min() + head_m
        if above.sum() >= min_points and (~above).sum() >= 3:
            q = q[above]
        out.append({"instance": imap.split_off(runs[host], q), "from": runs[host], "points": len(q)})
    return out


def absorb_pipe_pieces(imap, xyz: np.ndarray, *, max_points: int = 30, tol_m: float = 0.03, extend_m: float = 0.2,
                       share: float = 0.8, walls: np.ndarray | None = None, min_points: int = 1) -> list[tuple[int, int]]:
    """Join small pipe pieces (min_points up to under max_points, smallest first) to the larger pipe run whose axis
    holds them: at least `share` of the piece's points within the run's radius + tol_m of its axis and within
    extend_m beyond its ends (a stretch of one pipe that a mask or a re-cut left on its own), never through one of
    the (W, 4) walls (`walls.wall_crossings`: the pipe on the wall's far side is another). xyz (N, 3) metres;
    returns (run, piece) pairs."""
    walls = np.zeros((0, 4)) if walls is None else np.asarray(walls, float).reshape(-1, 4)
    pipes = [i for i, inst in imap.instances.items() if inst.label == "pipe"]
    size = {i: len(imap.points_of(i)) for i in pipes}
    axes = {}
    for i in pipes:
        if size[i] >= max_points:
            axes[i] = pipe_axis(xyz[imap.points_of(i)])
    joined = []
    for i in sorted((i for i in pipes if max(1, min_points) <= size[i] < max_points), key=lambda i: size[i]):
        idx = imap.points_of(i)
        rel_best, run = share, None
        for j, (c, d, t0, t1, radius) in axes.items():
            rel = xyz[idx] - c
            t = rel @ d
            near_axis = np.linalg.norm(rel - t[:, None] * d, axis=1) <= radius + tol_m
            on = near_axis & (t >= t0 - extend_m) & (t <= t1 + extend_m)
            if on.mean() < rel_best:
                continue
            end = c + float(np.clip(np.median(t), t0, t1)) * d
            if len(walls) and wall_crossings(xyz, walls, end, xyz[idx].mean(0), radius):
                continue
            rel_best, run = float(on.mean()), j
        if run is not None:
            imap.owner[idx] = run
            imap.instances[run].add_evidence(imap.instances[i].evidence)
            del imap.instances[i]
            joined.append((run, i))
    return joined


def off_surfaces(imap, xyz: np.ndarray, planes: np.ndarray, surface_m: float) -> np.ndarray:
    """(N,) bool: scan points beyond surface_m of every site plane (P, 4) and, for a surface instance's points, of
    that instance's own RANSAC plane too (a wall the site planes missed, in a room behind). xyz (N, 3) metres."""
    from asbuilt.core.planes import ransac_plane

    from .surfaces import SURFACES

    off = plane_distance(xyz, planes) > surface_m if len(planes) else np.ones(len(xyz), bool)
    for i in [i for i, inst in imap.instances.items() if inst.label in SURFACES]:
        own = imap.points_of(i)
        if len(own) >= 3:
            plane, _ = ransac_plane(xyz[own], surface_m)
            off[own] &= np.abs(xyz[own] @ plane[:3] + plane[3]) > surface_m
    return off


def surface_points_back(imap, xyz: np.ndarray, planes: np.ndarray, *, surface_m: float = 0.025,
                        reach_m: float = 0.2) -> dict[int, int]:
    """Pipe instances give the points they hold within surface_m of a site plane (P, 4) to the wall, floor or
    ceiling instance whose point lies nearest within reach_m, else to nobody: the strip of ceiling or wall behind a
    run that its masks took, out to the tail of the surface's range noise (2-2.5 cm; it skews the run's radius and
    hides the branches leaving it; a pipe on its clips keeps its own points a few centimetres off the plane).
    Emptied pipe instances are dropped. xyz (N, 3) metres; returns {pipe: points given}."""
    from .surfaces import surface_index, to_nearest_surface

    planes = np.asarray(planes, float).reshape(-1, 4)
    held = pipe_points(imap)
    if not len(planes) or not len(held):
        return {}
    back = held[plane_distance(xyz[held], planes) <= surface_m]
    if not len(back):
        return {}
    donors = imap.owner[back].copy()
    to_nearest_surface(imap, xyz, back, surface_index(imap, xyz), reach_m=reach_m)
    imap.strength[back[imap.owner[back] < 0]] = 0.0
    out = {int(i): int(n) for i, n in zip(*np.unique(donors, return_counts=True))}
    for i in out:
        if not (imap.owner == i).any():
            del imap.instances[i]
    return out


def hidden_runs(imap, xyz: np.ndarray, planes: np.ndarray, *, surface_m: float = 0.02, tol_m: float = 0.025,
                min_points: int = 10, min_length_m: float = 0.4, ring_m: tuple[float, float] = (0.03, 0.1),
                max_ring: float = 0.3) -> list[np.ndarray]:
    """Straight runs (index arrays) among the scan points off the surfaces (`off_surfaces`) that a wall, floor or
    ceiling, an unknown or nobody holds: a copper riser or supply on its clips a few centimetres off a wall that
    every mask gave to the wall or cut into unnamed pieces. A run has min_points within tol_m of its axis over
    at least min_length_m (gaps up to 30 cm) and stands alone: fewer than max_ring times its own points lie off
    the surfaces in the ring ring_m beyond its radius along it (a stripe of a plate or of a missed wall has its
    plate around it). A riser seen as a few points every 15-35 cm that a wall or an unknown holds is rarely drawn
    by the line search among all those points: the plumb columns among the held ones (`plumb_columns`) that no
    run took are runs too. xyz (N, 3) metres, planes (P, 4)."""
    from .surfaces import SURFACES

    off = off_surfaces(imap, xyz, np.asarray(planes, float).reshape(-1, 4), surface_m)
    hosts = [i for i, inst in imap.instances.items() if inst.label in (*SURFACES, "unknown")]
    pool = np.nonzero(off & ((imap.owner < 0) | np.isin(imap.owner, hosts)))[0]
    if len(pool) < min_points:
        return []
    s = RunSettings(tol_m=tol_m, min_points=min_points, min_length_m=min_length_m)
    others = np.nonzero(off)[0]
    runs = [pool[r] for r in straight_runs(xyz[pool], s)]
    held = np.setdiff1d(pool[imap.owner[pool] >= 0], np.concatenate([np.zeros(0, int), *runs]))
    out = []
    for idx in runs + plumb_columns(xyz, held):
        c, d, t0, t1, radius = pipe_axis(xyz[idx])
        rel = xyz[others] - c
        t = rel @ d
        dist = np.linalg.norm(rel - t[:, None] * d, axis=1)
        ring = (t >= t0) & (t <= t1) & (dist > radius + ring_m[0]) & (dist < radius + ring_m[1])
        if int(ring.sum()) < max_ring * len(idx):
            out.append(idx)
    return out


def plumb_columns(xyz: np.ndarray, pool: np.ndarray, *, across_m: float = 0.04, plumb_m: float = 0.35,
                  min_points: int = 8, min_height_m: float = 0.8, spread_m: tuple[float, float] = (0.01, 0.03),
                  reach_m: float = 0.05) -> list[np.ndarray]:
    """Plumb columns (index arrays) among the pool's points (indices into xyz (N, 3) metres): points linked within
    across_m across and plumb_m one above the other (`recut.plumb_parts`), at least min_points over min_height_m,
    spreading spread_m (RMS, seen from above) about their centre and none farther than reach_m from it: the two
    scan lines either side of a riser, not the single line of a plate or a door leaf seen edge-on (under 1 cm)
    nor a plate seen across."""
    out = []
    if len(pool) < min_points:
        return out
    comp = plumb_parts(xyz[pool], across_m, plumb_m)
    for k in np.unique(comp):
        idx = pool[comp == k]
        if len(idx) < min_points:
            continue
        q = xyz[idx]
        flat = np.linalg.norm(q[:, :2] - q[:, :2].mean(axis=0), axis=1)
        spread = float(np.sqrt((flat ** 2).mean()))
        if float(np.ptp(q[:, 2])) >= min_height_m and spread_m[0] <= spread <= spread_m[1] and flat.max() <= reach_m:
            out.append(idx)
    return out


def grow_along_axes(imap, xyz: np.ndarray, planes: np.ndarray, *, min_points: int = 10, min_length_m: float = 0.2,
                    max_radius_m: float = 0.08, tol_m: float = 0.02, gap_m: float = 0.3, surface_m: float = 0.02,
                    share: float = 0.6, plumb_cos: float = 0.9, wall_m: float = 0.15) -> dict[int, int]:
    """Pipe runs take the scan points on their own axis that masks gave to a wall, floor or ceiling they stand off,
    to an unknown that is a piece of them, or to nobody (a riser along a washroom wall seen as pieces between its
    clips): points within the run's radius + tol_m of its axis line, between its ends or reached from them in
    steps of at most gap_m. Runs of at least min_points and min_length_m, radius up to max_radius_m; surface points
    only beyond surface_m of every site plane (P, 4) and of their own instance's plane (a wall the site planes
    missed stays whole); an unknown only when `share` of its points off those planes
    lie on the axis (a basin a supply rises into is another object). A run grows no farther than the first point
    of another object (a fixture, a device, an unknown that is no piece of it) on its axis, nor through a wall
    (`walls.wall_crossings`); below a plumb run
    (|axis z| >= plumb_cos) farther than wall_m from every wall it takes only surface points: what hangs free under
    a drop is its device, where a riser runs on down its wall. Emptied unknowns are dropped. xyz (N, 3) metres;
    returns {run: points taken}."""
    from .surfaces import SURFACES

    planes = np.asarray(planes, float).reshape(-1, 4)
    counts = np.bincount(imap.owner[imap.owner >= 0], minlength=imap.next_id + 1)
    runs = sorted((i for i, inst in imap.instances.items() if inst.label == "pipe" and counts[i] >= min_points),
                  key=lambda i: -int(counts[i]))
    off_plane = off_surfaces(imap, xyz, planes, surface_m)
    surfaces = [i for i, inst in imap.instances.items() if inst.label in SURFACES]
    walls = wall_planes(planes)
    unknown = [i for i, inst in imap.instances.items() if inst.label == "unknown"]
    objects = [i for i, inst in imap.instances.items() if inst.label not in ("pipe", "unknown", *SURFACES)]
    out: dict[int, int] = {}
    for run in runs:
        idx = imap.points_of(run)
        c, d, t0, t1, radius = pipe_section_axis(xyz[idx])
        if t1 - t0 < min_length_m or radius > max_radius_m:
            continue
        pool = np.nonzero(((imap.owner < 0) | np.isin(imap.owner, unknown + surfaces + objects)) & off_plane)[0]
        rel = xyz[pool] - c
        t = rel @ d
        near = np.linalg.norm(rel - t[:, None] * d, axis=1) <= radius + tol_m
        pool, t = pool[near], t[near]
        owner = imap.owner[pool]
        pieces = [o for o, n in zip(*np.unique(owner[np.isin(owner, unknown)], return_counts=True))
                  if n >= share * int(((imap.owner == o) & off_plane).sum())]
        blocked = np.isin(owner, objects) | (np.isin(owner, unknown) & ~np.isin(owner, pieces))
        t_block, pool, t, owner = t[blocked], pool[~blocked], t[~blocked], owner[~blocked]
        if abs(float(d[2])) >= plumb_cos and not (len(walls) and float(plane_distance(c[None], walls)[0]) <= wall_m):
            keep = ~(t < t0 if d[2] > 0 else t > t1) | np.isin(owner, surfaces)
            pool, t = pool[keep], t[keep]
        take = (t >= t0) & (t <= t1)
        for end, far in ((t1, max(t1, t.max(initial=t1))), (t0, min(t0, t.min(initial=t0)))):
            if far != end:
                hits = wall_crossings(xyz, walls, c + end * d, c + far * d, radius)
                t_block = np.r_[t_block, [end + f * (far - end) for f in hits]]
        up = t_block[t_block > t1].min(initial=np.inf)
        down = t_block[t_block < t0].max(initial=-np.inf)
        for ahead, end in (((t > t1) & (t < up), t1), ((t < t0) & (t > down), t0)):
            steps = np.nonzero(ahead)[0]
            steps = steps[np.argsort(np.abs(t[steps] - end))]
            stop = np.nonzero(np.diff(np.concatenate([[0.0], np.abs(t[steps] - end)])) > gap_m)[0]
            take[steps[:stop[0] if len(stop) else len(steps)]] = True
        got = pool[take]
        if not len(got):
            continue
        donors = {int(o) for o in imap.owner[got] if o >= 0}
        imap.owner[got] = run
        imap.strength[got] = float(np.median(imap.strength[idx]))
        for o in donors:
            if imap.instances[o].label == "unknown" and not (imap.owner == o).any():
                del imap.instances[o]
        out[run] = int(len(got))
    return out


def resegment_pipes(imap, xyz: np.ndarray, planes: np.ndarray | None = None, s: RunSettings = RunSettings()) -> list[dict]:
    """Re-cut the points of every pipe instance of an `InstanceMap` into straight runs cut at tees and where they
    pass through a wall (`walls.wall_sides`) (`recut_instances`); xyz (N, 3) metres, planes (P, 4) the site's
    walls, floor and ceiling. Runs lying on one of those planes are stripes of the surface, not pipes."""
    planes = np.zeros((0, 4)) if planes is None else np.asarray(planes, float).reshape(-1, 4)
    walls = wall_planes(planes)
    ids = [i for i, inst in imap.instances.items() if inst.label == "pipe"]
    if not ids:
        return []
    idx = np.nonzero(np.isin(imap.owner, ids))[0]
    pts = xyz[idx]
    runs = join_strips(pts, straight_runs(pts, s), s)
    runs = [r for r in cut_at_tees(pts, runs + hanging_bars(pts, runs, s), s)
            if len(r) >= s.min_points and float(np.median(plane_distance(pts[r], planes))) > s.surface_m]
    runs = [r[side == k] for r in runs for side in [wall_sides(xyz, pts[r], walls)[0]]
            for k in np.unique(side) if (side == k).sum() >= s.min_points]
    if not runs:
        return []
    return recut_instances(imap, ids, idx, runs, xyz, attach_m=s.attach_m)


def pipe_section_axis(points: np.ndarray, max_radius_m: float = 0.13,
                      seen: tuple | None = None) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """`pipe_axis` of (N, 3) pipe points (`seen`, when already fitted) with the axis moved from the centroid of the
    seen side to the centre of their cross-section circle when one fits (`robust_circle`): (centre, unit axis,
    t_min, t_max, radius)."""
    from asbuilt.core.features import robust_circle

    c, d, t0, t1, radius = pipe_axis(points) if seen is None else seen
    uv = _cross_section(points - c, d)
    fit = robust_circle(uv, max_radius_m)
    if fit is None or fit[2].mean() < 0.6:
        return c, d, t0, t1, radius
    centre, r, _ = fit
    u, v = _section_basis(d)
    return c + centre[0] * u + centre[1] * v, d, t0, t1, float(r)


def pipe_runs(imap, xyz: np.ndarray, min_points: int, fit=pipe_axis):
    """(instance id, point indices, fit(points)) of every pipe instance of at least min_points; fit gives
    (centre (3,), unit axis (3,), t_min, t_max, radius) from (N, 3) metre points (`pipe_axis`,
    `pipe_section_axis`)."""
    for inst_id in [i for i, inst in imap.instances.items() if inst.label == "pipe"]:
        idx = imap.points_of(inst_id)
        if len(idx) >= min_points:
            yield inst_id, idx, fit(xyz[idx])


def branch_stubs(imap, xyz: np.ndarray, planes: np.ndarray, *, min_points: int = 20, reach_m: float = 0.35,
                 touch_m: float = 0.08, stub_m: float = 0.05, free_m: float = 0.08, end_margin_m: float = 0.15,
                 min_stub_points: int = 3, link_m: float = 0.06, own_m: float = 0.03) -> list[dict]:
    """Branches leaving horizontal pipe runs mid-way though too little of them was scanned to be runs of their
    own (a drop to a sprinkler head, a riser to a branch above): clusters of at least `min_stub_points` scan
    points that belong to no other instance or to an unknown, valve or sprinkler one (a valve is a joint too),
    lie off the site's planes (P, 4), touch the pipe's surface (within touch_m), stand out at least stub_m
    beyond it within reach_m of its axis, and whose far end stays free_m off every plane (a hanger or a wall
    bracket reaches its surface: its last point more than 2 cm off it lies within the link distance and those
    2 cm of it) and does not reach one along the stub's line (`_reaches_plane`: a hanger rod scanned sparsely
    up to a ceiling a mask took its top with); the run's own points more than own_m outside its radius count too
    (the root of a branch that a re-cut gave to the run). xyz (N, 3) metres; one {"instance", "t", "points",
    "axis": (centre, unit direction, radius)} per stub, t its position along the run's axis."""
    from scipy.spatial import cKDTree

    planes = np.asarray(planes, float).reshape(-1, 4)
    loose = [i for i, inst in imap.instances.items() if inst.label in ("unknown", "valve", "sprinkler")]
    candidates = np.nonzero((imap.owner < 0) | np.isin(imap.owner, loose))[0]
    candidates = candidates[np.isfinite(xyz[candidates]).all(axis=1)]
    if len(candidates):
        candidates = candidates[plane_distance(xyz[candidates], planes) > 0.02]
    if not len(candidates):
        return []
    tree = cKDTree(xyz[candidates])
    out = []
    for inst_id, idx, (c, d, t0, t1, radius) in pipe_runs(imap, xyz, min_points, pipe_section_axis):
        if abs(float(d[2])) > 0.3 or t1 - t0 < 2 * end_margin_m:
            continue
        near = candidates[tree.query_ball_point(c + 0.5 * (t0 + t1) * d, 0.5 * (t1 - t0) + reach_m)]
        own = idx[np.linalg.norm((xyz[idx] - c) - np.outer((xyz[idx] - c) @ d, d), axis=1) > radius + own_m]
        near = np.concatenate([near, own[plane_distance(xyz[own], planes) > 0.02]]) if len(own) else near
        if not len(near):
            continue
        rel = xyz[near] - c
        t = rel @ d
        radial = np.linalg.norm(rel - t[:, None] * d, axis=1)
        keep = (radial <= reach_m) & (radial > radius + 0.01) & (t > t0 + end_margin_m) & (t < t1 - end_margin_m)
        near, t, radial = near[keep], t[keep], radial[keep]
        if len(near) < min_stub_points:
            continue
        parts = connected_parts(xyz[near], link_m)
        for k in np.unique(parts):
            m = parts == k
            if m.sum() < min_stub_points or radial[m].min() > radius + touch_m or radial[m].max() < radius + stub_m:
                continue
            far = xyz[near[m]][np.argmax(radial[m])]
            root = xyz[near[m]][np.argmin(radial[m])]
            if float(plane_distance(far[None], planes)[0]) < free_m or _reaches_plane(xyz, far, far - root, planes):
                continue
            out.append({"instance": inst_id, "t": float(np.median(t[m][radial[m] <= radial[m].min() + 0.03])),
                        "points": near[m], "axis": (c, d, radius)})
    return out


def _reaches_plane(xyz: np.ndarray, start: np.ndarray, direction: np.ndarray, planes: np.ndarray, *,
                   max_m: float = 0.3, width_m: float = 0.02, step_m: float = 0.08) -> bool:
    """Whether the line from `start` along `direction` meets one of the planes (P, 4) within max_m and scan points
    xyz (N, 3) of any owner lie along it within width_m, no step between them (nor from start, nor to the plane)
    over step_m: a rod or bracket running on to a surface. Metres."""
    n = float(np.linalg.norm(direction))
    if n < 1e-9 or not len(planes):
        return False
    d = direction / n
    for w in planes:
        toward = float(w[:3] @ d)
        if abs(toward) < 1e-6:
            continue
        s = -(float(w[:3] @ start) + w[3]) / toward
        if not 0.0 < s <= max_m:
            continue
        box = np.nonzero(near_axis_box(xyz, start, d, 0.0, s, width_m))[0]
        rel = xyz[box] - start
        t = rel @ d
        on = (t > 0) & (t < s) & (np.linalg.norm(rel - np.outer(t, d), axis=1) <= width_m)
        if np.diff(np.sort(np.r_[0.0, t[on], s])).max() <= step_m:
            return True
    return False


def cut_at_branches(imap, xyz: np.ndarray, stubs: list[dict], *, min_points: int = 20) -> list[dict]:
    """Cut pipe runs where the `branch_stubs` leave them: a pipe segment goes from joint to joint; a cut that
    would leave a piece of fewer than `min_points` points is not made. xyz (N, 3) metres; returns {"instance",
    "cut_at", "new"} per cut, the part beyond the cut a new instance with the same evidence."""
    by_run: dict[int, list[dict]] = {}
    for st in stubs:
        by_run.setdefault(st["instance"], []).append(st)
    out = []
    for inst_id, runs in by_run.items():
        idx = imap.points_of(inst_id)
        c, d, _ = runs[0]["axis"]
        tp = (xyz[idx] - c) @ d
        bounds = np.sort([st["t"] for st in runs])
        piece = np.searchsorted(bounds, tp)
        while len(bounds) and np.bincount(piece, minlength=len(bounds) + 1).min() < min_points:
            small = int(np.argmin(np.bincount(piece, minlength=len(bounds) + 1)))
            bounds = np.delete(bounds, min(small, len(bounds) - 1))
            piece = np.searchsorted(bounds, tp)
        for q in np.unique(piece)[1:]:
            new = imap.split_off(inst_id, idx[piece == q])
            out.append({"instance": inst_id, "cut_at": (c + bounds[q - 1] * d).tolist(), "new": new})
    return out


def stub_heads(imap, xyz: np.ndarray, stubs: list[dict], *, head_m: float = 0.05, below_m: float = 0.05,
               min_points: int = 3) -> list[tuple[np.ndarray, dict]]:
    """Where a terminal device should be on the `branch_stubs` that hang down from their run (lowest point more
    than below_m under the pipe): the stub's points within head_m of its lowest point (at least min_points, not
    already most of a sprinkler instance), each with the drop it hangs from as a pipe axis segment {start, end,
    radius} (from the run's axis to the head's top, metres), for labelling the head with the pipe it sits on."""
    out = []
    for st in stubs:
        c, d, radius = st["axis"]
        pts = st["points"]
        z = xyz[pts, 2]
        top = c + st["t"] * d
        if float(z.min()) > float(top[2]) - radius - below_m:
            continue
        head = pts[z <= z.min() + head_m]
        owners = imap.owner[head]
        sprinkler = [o for o in owners if o >= 0 and imap.instances[int(o)].label == "sprinkler"]
        if len(head) < min_points or len(sprinkler) > 0.5 * len(head):
            continue
        end = xyz[head].mean(axis=0)
        end[2] = float(xyz[head, 2].max())
        out.append((head, {"start": top.tolist(), "end": end.tolist(), "radius": 0.0}))
    return out


def _standing_bar(p: np.ndarray, *, min_points: int, min_length_m: float, max_width: float) -> bool:
    """Whether (N, 3) metre points are a straight bar: at least min_points, at least min_length_m long, at most
    max_width as wide (second principal spread over the first)."""
    if len(p) < min_points:
        return False
    c = p - p.mean(axis=0)
    _, sv, vt = np.linalg.svd(c, full_matrices=False)
    t = c @ vt[0]
    return float(t.max() - t.min()) >= min_length_m and sv[1] <= max_width * sv[0]


def stripes_to_surfaces(imap, xyz: np.ndarray, planes: np.ndarray, *, surface_m: float = 0.02,
                        labels: tuple[str, ...] = ("wall", "floor", "ceiling"), reach_m: float = 0.3,
                        standing_m: float = 0.03, bar_points: int = 10, bar_length_m: float = 0.2,
                        bar_width: float = 0.2, kinds: tuple[str, ...] = ("pipe", "valve")) -> list[tuple[int, int]]:
    """Give instances of `kinds` whose points lie on a site plane (P, 4) — median distance at most surface_m, a
    strip of a wall or ceiling that a mask or a cut left as a pipe, or a patch of it that a re-cut pipe run named
    a valve kept as it lost its pipe points (a valve stands off the wall and ceiling with its pipe) — to the
    surface instance on that plane whose points come nearest (within reach_m). A straight bar of the instance's
    points standing more than standing_m off that plane (a riser clipped to the wall, masked with the wall behind
    it) stays the pipe; only the rest goes. xyz (N, 3) metres; returns (surface, stripe) pairs."""
    from scipy.spatial import cKDTree

    planes = np.asarray(planes, float).reshape(-1, 4)
    if not len(planes):
        return []

    def median_distances(idx: np.ndarray) -> np.ndarray:
        return np.median(np.abs(xyz[idx] @ planes[:, :3].T + planes[:, 3]), axis=0)

    stripes = []
    for i in [i for i, inst in imap.instances.items() if inst.label in kinds]:
        idx = imap.points_of(i)
        if len(idx):
            d = median_distances(idx)
            k = int(np.argmin(d))
            if d[k] <= surface_m:
                stripes.append((i, idx, k))
    if not stripes:
        return []
    on_plane: dict[int, tuple[int, np.ndarray]] = {}
    for i in [i for i, inst in imap.instances.items() if inst.label in labels]:
        idx = imap.points_of(i)
        if len(idx):
            on_plane[i] = (int(np.argmin(median_distances(idx))), idx)
    out = []
    trees: dict[int, "cKDTree"] = {}
    for i, idx, k in stripes:
        best, best_d = None, reach_m
        for j, (plane, sidx) in on_plane.items():
            if plane != k:
                continue
            if j not in trees:
                trees[j] = cKDTree(xyz[sidx])
            dist = float(trees[j].query(xyz[idx], k=1)[0].min())
            if dist <= best_d:
                best, best_d = j, dist
        if best is not None:
            off = np.abs(xyz[idx] @ planes[k, :3] + planes[k, 3]) > standing_m
            if _standing_bar(xyz[idx[off]], min_points=bar_points, min_length_m=bar_length_m, max_width=bar_width):
                imap.owner[idx[~off]] = best
            else:
                imap.owner[idx] = best
                del imap.instances[i]
            out.append((best, i))
    return out


def split_off_runs(imap, inst_id: int, xyz: np.ndarray, planes: np.ndarray, s: RunSettings = RunSettings(), *,
                   explained: float = 0.8, max_runs: int = 4, min_surface: float = 0.35) -> list[dict]:
    """Cut an instance that is a pipe run and a patch of the wall or ceiling behind it (a mask that leaked) into
    its straight runs: at most max_runs straight runs must explain `explained` of the points off the site's
    planes (P, 4) (a bowl or a box needs many more), and at least min_surface of the points must lie on a plane
    (a window's mullions or a door's frame, also straight bars, come with little of the wall; 0 for an instance
    touching a pipe, a junction seen apart from its run). The surface points go to the nearest other instance
    close by, or to nobody; the runs keep the instance's evidence until they are labelled again. xyz (N, 3)
    metres; returns the records of `recut_instances`, [] when the instance is not such a run."""
    idx = imap.points_of(inst_id)
    runs = run_pieces(xyz[idx], planes, s, explained=explained, max_runs=max_runs, min_surface=min_surface)
    if not runs:
        return []
    return recut_instances(imap, [inst_id], idx, runs, xyz, attach_m=s.tol_m)


def run_pieces(points: np.ndarray, planes: np.ndarray, s: RunSettings = RunSettings(), *, explained: float = 0.8,
               max_runs: int = 4, min_surface: float = 0.35) -> list[np.ndarray]:
    """The straight runs (index arrays into the (N, 3) metre points) when the points are a pipe run and a patch
    of a site plane (P, 4) behind it as `split_off_runs` asks, else []."""
    off = np.nonzero(plane_distance(points, np.asarray(planes, float).reshape(-1, 4)) > s.surface_m)[0]
    if len(off) < 2 * s.min_points or len(off) > (1.0 - min_surface) * len(points):
        return []
    found = straight_runs(points[off], replace(s, max_runs=max_runs))
    runs = [off[r] for r in cut_at_tees(points[off], found, s) if len(r) >= s.min_points]
    return runs if sum(len(r) for r in runs) >= explained * len(off) else []


def pipe_points(imap) -> np.ndarray:
    """Indices (K,) of the scan points owned by pipe instances."""
    return np.nonzero(np.isin(imap.owner, [i for i, inst in imap.instances.items() if inst.label == "pipe"]))[0]


def touching_pipes(imap, xyz: np.ndarray, ids: list[int], *, reach_m: float = 0.06) -> set[int]:
    """The instances of `ids` with a scan point within reach_m of a pipe instance's point (a junction's drop, head
    or stub that a mask saw apart from its run; a run's scan lines lie up to 5 cm apart, so the piece's nearest
    point can be that far from the run's). xyz (N, 3) metres."""
    from scipy.spatial import cKDTree

    on_pipes = pipe_points(imap)
    if not len(on_pipes):
        return set()
    tree = cKDTree(xyz[on_pipes])
    out = set()
    for i in ids:
        idx = imap.points_of(i)
        if len(idx) and np.isfinite(tree.query(xyz[idx], k=1, distance_upper_bound=reach_m)[0]).any():
            out.add(i)
    return out


def free_pieces_on_pipes(imap, xyz: np.ndarray, planes: np.ndarray, *, off_m: float = 0.02, link_m: float = 0.04,
                         reach_m: float = 0.03, min_points: int = 5, max_points: int = 150) -> list[np.ndarray]:
    """Clusters of the scan points no instance owns, standing more than off_m off every site plane (P, 4), linked
    closer than link_m, of min_points..max_points, that come within reach_m of a pipe instance: drops, heads and
    fittings that every mask left out. xyz (N, 3) metres; index arrays."""
    from scipy.spatial import cKDTree

    free = free_off_plane(imap, xyz, planes, off_m)
    on_pipes = pipe_points(imap)
    if len(free) < min_points or not len(on_pipes):
        return []
    comp = connected_parts(xyz[free], link_m)
    tree = cKDTree(xyz[on_pipes])
    out = []
    for k, n in zip(*np.unique(comp, return_counts=True)):
        if min_points <= n <= max_points:
            idx = free[comp == k]
            if float(tree.query(xyz[idx], k=1)[0].min()) <= reach_m:
                out.append(idx)
    return out


def drop_ends(imap, xyz: np.ndarray, ceiling_z: float, *, device_m: float = 0.07, hang_m: float = 0.6,
              free_m: float = 0.06, min_points: int = 6, max_share: float = 0.85,
              labels: tuple[str, ...] = ("pipe",)) -> list[np.ndarray]:
    """The lower ends of drops, where a terminal device (a sprinkler head) should be: for every instance labelled
    one of `labels` (a pipe; an unnamed drop seen with its head) of at least min_points that runs plumb (within
    about 25 degrees), reaches within hang_m of the ceiling and has no other instance's point within free_m below
    its lowest point, the points within device_m of that end (at least 3, at most max_share of the instance).
    xyz (N, 3) metres (z up); index arrays."""
    from scipy.spatial import cKDTree

    others_all = np.nonzero(imap.owner >= 0)[0]
    tree = cKDTree(xyz[others_all]) if len(others_all) else None
    out = []
    for inst in imap.instances.values():
        idx = imap.points_of(inst.id)
        if inst.label not in labels or len(idx) < min_points or tree is None:
            continue
        _, d = fit_axis(xyz[idx])
        z = xyz[idx, 2]
        if abs(float(d[2])) < 0.9 or ceiling_z - float(z.max()) > hang_m:
            continue
        near = others_all[tree.query_ball_point(xyz[idx[np.argmin(z)]], free_m)]
        near = near[imap.owner[near] != inst.id]
        if (xyz[near, 2] < z.min() - 0.01).any():
            continue
        end = idx[z < z.min() + device_m]
        if 3 <= len(end) <= max_share * len(idx):
            out.append(end)
    return out


def fittings_not_devices(imap, xyz: np.ndarray, *, ratio: float = 1.35, reach_m: float = 0.2, off_m: float = 0.08,
                         beside_m: float = 0.4, keep: float = 2.0, hang_m: float = 0.01,
                         min_pipe_points: int = 10, tee_r: float = 2.2, tee_m: float = 0.03,
                         tees: list | None = None) -> list[tuple[int, int]]:
    """Give back to its pipe every 'valve' or 'sprinkler' that is a piece or a fitting of it: a collar, a clamp
    band or an elbow hugs the pipe where a valve's body and flanges bulge 1.6-1.9 radii out, a tee holds the top
    of the drop leaving it (`_drop_inside`: a valve's body ends 1.9 radii below a level run), and a sprinkler
    head hangs below the lower end of its drop, never level with a run. The host is the pipe whose axis, extended
    by reach_m at its ends, passes closest to the device's centre (within off_m). Distances are taken from the
    centre of the host's cross-section circle: a valve whose points' median distance is under `ratio` times that
    of the host's own points within beside_m along the axis, and a sprinkler whose centre is not more than hang_m
    below the host's lowest point (level with a run: a patch of its underside, whatever circle a run seen as a
    shallow arc fits), are part of the pipe. Its points within `keep` times the larger of those distances join the
    host; the rest (a hanger rod, a patch of ceiling, the drop below a tee) are left unowned; the device's votes go
    with it; a tee's point on the run's axis (3,) goes to `tees` when given (the run stays cut there). xyz (N, 3)
    metres, z up; returns (pipe id, device id) pairs."""
    pipes = {}
    for inst in imap.instances.values():
        if inst.label == "pipe":
            idx = imap.points_of(inst.id)
            if len(idx) >= min_pipe_points:
                pipes[inst.id] = (idx, pipe_axis(xyz[idx]))
    out = []
    for inst in [i for i in imap.instances.values() if i.label in ("valve", "sprinkler")]:
        idx = imap.points_of(inst.id)
        if len(idx) < 3:
            continue
        p = xyz[idx]
        centre = p.mean(axis=0)
        best, host = off_m, None
        for pid, (_, (c, d, t0, t1, _)) in pipes.items():
            rel = centre - c
            t = float(rel @ d)
            off = float(np.linalg.norm(rel - t * d))
            if t0 - reach_m <= t <= t1 + reach_m and off <= best:
                best, host = off, pid
        if host is None:
            continue
        q = xyz[pipes[host][0]]
        if inst.label == "sprinkler" and float(centre[2]) < float(q[:, 2].min()) - hang_m:
            continue
        c, d, *_ = pipe_section_axis(q)
        tq = (q - c) @ d
        beside = np.abs(tq - float((centre - c) @ d)) <= beside_m
        q = q[beside] if beside.sum() >= 5 else q

        pipe_r = float(np.median(np.linalg.norm(_cross_section(q - c, d), axis=1)))
        r = np.linalg.norm(_cross_section(p - c, d), axis=1)
        med = float(np.median(r))
        sprinkler = inst.label == "sprinkler"
        drop = None if sprinkler else _drop_inside(p, c, d, pipe_r, tee_r, tee_m)
        if not sprinkler and med >= ratio * pipe_r and drop is None:
            continue
        if drop is not None and tees is not None:
            tees.append((c + float(np.median((drop - c) @ d)) * d).tolist())
        hug = r <= keep * (max(pipe_r, med) if sprinkler else pipe_r)
        imap.owner[idx[hug]] = host
        imap.owner[idx[~hug]] = -1
        del imap.instances[inst.id]
        out.append((host, inst.id))
    return out


def _drop_inside(p: np.ndarray, c: np.ndarray, d: np.ndarray, pipe_r: float, tee_r: float, tee_m: float,
                 min_points: int = 3) -> np.ndarray | None:
    """The (K, 3) points, of the (N, 3) points p, hanging more than tee_r radii + tee_m under the axis (centre c,
    unit direction d) of a level pipe of radius pipe_r when there are min_points of them (a drop leaving it, which
    no valve body reaches), else None. Metres, z up."""
    if abs(float(d[2])) > 0.3:
        return None
    t = (p - c) @ d
    low = p[p[:, 2] - (c[2] + t * d[2]) < -(tee_r * pipe_r + tee_m)]
    return low if len(low) >= min_points else None


def inline_bulges(imap, xyz: np.ndarray, planes: np.ndarray, *, min_points: int = 30, bin_m: float = 0.02,
                  gap_m: float = 0.08, bulge_m: float = 0.015, reach_m: float = 0.15, beyond_m: float = 0.1,
                  min_len_m: float = 0.08, max_len_m: float = 0.4, end_margin_m: float = 0.05,
                  min_bulge_points: int = 5, link_m: float = 0.05, surface_m: float = 0.02,
                  past_m: float = 0.3) -> list[dict]:
    """Inline devices that masks gave to the run they sit on (a valve's body, flanges and lever): a stretch of a
    pipe run, min_len_m to max_len_m long and end_margin_m clear of its ends or on its axis up to past_m beyond
    an end (a valve between the run and a short stub that masks left to nobody), where at least min_bulge_points scan
    points (the run's own, free ones, an unknown's or a valve's, off the site's planes (P, 4)) stand between
    bulge_m beyond the run's radius and reach_m off its axis (`pipe_section_axis`: measured from the run's
    cross-section circle, not from the centroid of its seen side, off which the far side of the run stands out as
    far as a valve's body), and none of them links (link_m) to points standing further out, up to beyond_m, that
    link on to points further out still (a branch, a drop, a hanger leaves the run and goes on; a device ends beside
    it: the handwheel of a main's valve stands 15-20 cm off its axis). A stretch bridges gaps up to
    gap_m along the axis (a sparse scan leaves 4-8 cm between its points on a valve's body). xyz (N, 3) metres;
    one {"instance", "points", "segment"} per bulge: the scan points of the stretch and bin_m past its ends
    within reach_m of the axis (the run's own there too: the device's body wraps the pipe) and the run as a pipe
    segment {start, end, radius} for labelling them (`_seen_segment`)."""
    planes = np.asarray(planes, float).reshape(-1, 4)
    loose = [i for i, inst in imap.instances.items() if inst.label in ("unknown", "valve")]
    out = []
    for inst_id, idx, seen in pipe_runs(imap, xyz, min_points, pipe_axis):
        c, d, t0, t1, radius = pipe_section_axis(xyz[idx], seen=seen)
        if t1 - t0 < 2 * end_margin_m + min_len_m:
            continue
        near = np.nonzero(near_axis_box(xyz, c, d, t0 - past_m, t1 + past_m, reach_m + 2 * beyond_m))[0]
        near = near[(imap.owner[near] < 0) | np.isin(imap.owner[near], loose + [inst_id])]
        near = near[plane_distance(xyz[near], planes) > surface_m] if len(planes) and len(near) else near
        if not len(near):
            continue
        rel = xyz[near] - c
        t = rel @ d
        radial = np.linalg.norm(rel - t[:, None] * d, axis=1)
        inner = ((t > t0 + end_margin_m) & (t < t1 - end_margin_m)) | ((t > t0 - past_m) & (t < t0)) | (
            (t > t1) & (t < t1 + past_m))
        bulge = inner & (radial > radius + bulge_m) & (radial <= reach_m)
        if bulge.sum() < min_bulge_points:
            continue
        outer = near[(radial > reach_m) & (radial <= reach_m + beyond_m)]
        far = near[(radial > reach_m + beyond_m) & (radial <= reach_m + 2 * beyond_m)]
        parts = connected_parts(xyz[outer], link_m) if len(outer) and len(far) else None
        for lo, hi in _stretches(t[bulge], gap_m):
            if hi - lo < min_len_m or hi - lo > max_len_m:
                continue
            here = bulge & (t >= lo) & (t <= hi)
            if here.sum() < min_bulge_points or (
                    parts is not None and _leaves(xyz[near[here]], xyz[outer], parts, xyz[far], link_m)):
                continue
            pts = near[(t >= lo - bin_m) & (t <= hi + bin_m) & (radial <= reach_m)]
            out.append({"instance": inst_id, "points": pts, "segment": _seen_segment(seen)})
    return out


def near_axis_box(xyz: np.ndarray, c: np.ndarray, d: np.ndarray, t0: float, t1: float, margin_m: float) -> np.ndarray:
    """(N,) bool: which (N, 3) points lie in the axis-aligned box around the axis segment c + t d, t in [t0, t1],
    grown by margin_m (metres)."""
    a, b = c + t0 * d, c + t1 * d
    return ((xyz >= np.minimum(a, b) - margin_m) & (xyz <= np.maximum(a, b) + margin_m)).all(1)


def _stretches(t: np.ndarray, gap_m: float) -> list[tuple[float, float]]:
    """(first, last) positions of the stretches of (K,) axis positions t that no gap wider than gap_m breaks
    (metres)."""
    if not len(t):
        return []
    ts = np.sort(t)
    breaks = np.nonzero(np.diff(ts) > gap_m)[0]
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, len(ts) - 1]
    return [(float(ts[a]), float(ts[e])) for a, e in zip(starts, ends)]


def _seen_segment(seen: tuple) -> dict:
    """A run's `pipe_axis` fit (the line through its seen side and its points' median distance from it) as the pipe
    segment {start, end, radius} a device on it is labelled against (the pipe the labeller's thickness rule measures
    a device against, as for a run's other devices)."""
    c, d, t0, t1, radius = seen
    return {"start": (c + t0 * d).tolist(), "end": (c + t1 * d).tolist(), "radius": radius}


def _leaves(body: np.ndarray, outer: np.ndarray, part: np.ndarray, far: np.ndarray, link_m: float) -> bool:
    """Whether something leaves a bulge's (K, 3) points: a connected part (`part`, the (M,) labels of
    `connected_parts` at link_m) of the (M, 3) points outer that comes within link_m of them links on to the
    (F, 3) points far (metres)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(body).query(outer, k=1, distance_upper_bound=link_m)
    touching = np.isin(part, part[np.isfinite(d)])
    return bool(touching.any()) and _links(outer[touching], far, link_m)


def _links(a: np.ndarray, b: np.ndarray, link_m: float) -> bool:
    """Whether any of the (K, 3) points a lies within link_m of any of the (M, 3) points b."""
    from scipy.spatial import cKDTree

    return bool(np.isfinite(cKDTree(b).query(a, k=1, distance_upper_bound=link_m)[0]).any())



def bridge_runs(imap, xyz: np.ndarray, planes: np.ndarray, *, min_points: int = 10, angle_deg: float = 10.0,
                tol_m: float = 0.02, step_m: float = 0.1, min_gap_m: float = 0.15, max_gap_m: float = 1.5,
                min_fill: int = 5, surface_m: float = 0.02, known_joints: list | None = None,
                joint_m: float = 0.1) -> list[tuple[int, int, int]]:
    """Two collinear pieces of one pipe run (parallel within angle_deg, each on the other's axis line within the
    larger radius + tol_m) with a gap of min_gap_m..max_gap_m between them that the scan points on that line fill
    (at least min_fill within the radius + tol_m of the joint axis, off every site plane (P, 4) by surface_m, no
    step along it over step_m) held by nobody or by instances that are neither pipes nor devices (an unknown or a
    window a mask joined the stretch to): the first takes the second and those points. No pieces join across a
    joint (`junction_points`: a device, another pipe's end, a known tee within joint_m of the gap). xyz (N, 3)
    metres; returns (kept, absorbed, points taken) triples."""
    from .lifting import JUNCTION_LABELS, _absorb, fit_axis, junction_points

    planes = np.asarray(planes, float).reshape(-1, 4)
    out = []
    changed = True
    while changed:
        changed = False
        hard = {i for i, inst in imap.instances.items() if inst.label in JUNCTION_LABELS}
        runs = list(pipe_runs(imap, xyz, min_points, pipe_axis))
        joints = junction_points(imap, xyz, known=known_joints)
        for k, (a, ia, (ca, da, a0, a1, ra)) in enumerate(runs):
            for b, ib, (cb, db, b0, b1, rb) in runs[k + 1:]:
                if abs(float(da @ db)) < np.cos(np.radians(angle_deg)):
                    continue
                both = np.concatenate([ia, ib])
                c, d = fit_axis(xyz[both])
                r = max(ra, rb) + tol_m
                ta, tb = (xyz[ia] - c) @ d, (xyz[ib] - c) @ d
                off = [np.median(np.linalg.norm(xyz[i] - c - np.outer(t, d), axis=1)) for i, t in ((ia, ta), (ib, tb))]
                if max(off) > r:
                    continue
                lo, hi = (ta.max(), tb.min()) if ta.mean() < tb.mean() else (tb.max(), ta.min())
                if not min_gap_m <= hi - lo <= max_gap_m:
                    continue
                mid = c + 0.5 * (lo + hi) * d
                if any(j not in (a, b) and float(np.linalg.norm(q - mid)) <= 0.5 * (hi - lo) + joint_m
                       for j, q, _ in joints):
                    continue
                cand = np.flatnonzero(near_axis_box(xyz, c, d, lo, hi, r))
                t = (xyz[cand] - c) @ d
                radial = np.linalg.norm(xyz[cand] - c - np.outer(t, d), axis=1)
                cand = cand[(t > lo) & (t < hi) & (radial <= r)]
                if len(planes) and len(cand):
                    cand = cand[plane_distance(xyz[cand], planes) > surface_m]
                owners = imap.owner[cand]
                if len(cand) < min_fill or np.isin(owners, list(hard)).any():
                    continue
                if np.diff(np.sort(np.r_[lo, (xyz[cand] - c) @ d, hi])).max() > step_m:
                    continue
                imap.owner[cand] = a
                _absorb(imap, a, b, ib)
                for i in set(owners[owners >= 0].tolist()) - {a, b}:
                    if i in imap.instances and not (imap.owner == i).any():
                        del imap.instances[i]
                out.append((a, b, len(cand)))
                changed = True
                break
            if changed:
                break
    return out
