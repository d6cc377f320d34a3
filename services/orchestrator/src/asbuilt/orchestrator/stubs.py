"""Pipes too thinly scanned for any mask at a run's end: the stretch of a main between its valve and the wall it
enters, read from the free or unnamed scan points on the run's axis beyond the device, and the elbow by which a run
laid along a wall turns into it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lifting import pipe_axis
from .recut import plane_distance
from .walls import wall_crossings, wall_planes


@dataclass(frozen=True)
class StubSettings:
    """Thresholds of the stub search beyond a device (metres unless said)."""

    min_run_points: int = 20
    """Runs the device sits on have at least this many points."""
    on_axis_m: float = 0.08
    """The device's centre lies within the run's radius + this of the run's axis."""
    tol_m: float = 0.02
    """Stub points lie within the run's radius + this of its axis."""
    start_m: float = 0.15
    """The stub's first point lies within this beyond the device's far edge."""
    step_m: float = 0.1
    """No gap between the stub's points along the axis over this."""
    max_m: float = 1.0
    """The stub reaches at most this beyond the device."""
    surface_m: float = 0.02
    """Points this close to a site plane are the surface's, not the stub's."""
    wall_m: float = 0.1
    """The stub ends this close to a wall it enters (or at a wall it passes through)."""
    min_points: int = 5
    """Fewest points of a stub."""


def stubs_beyond_devices(imap, xyz: np.ndarray, planes: np.ndarray, s: StubSettings = StubSettings()) -> list[dict]:
    """For every valve on a pipe run (its centre within the run's radius + on_axis_m of the axis, beyond the run's
    end), the scan points that nobody holds, or an unnamed instance holds (a mask over the stub and the wall corner
    it enters), on the run's axis line past the device (within radius + tol_m, off the site planes (P, 4) by
    surface_m, starting within start_m of the device's far edge, no gap over step_m) up to the wall the pipe enters
    (its last point within wall_m of a wall plane, or a wall it passes through: `walls.wall_crossings`) become a
    pipe of their own with the run's evidence when there are at least min_points (loose pieces of the valve's own
    body end at no wall). xyz (N, 3) metres; returns {"run", "device", "pipe", "points"} per stub made."""
    planes = np.asarray(planes, float).reshape(-1, 4)
    walls = wall_planes(planes)
    if not len(walls):
        return []
    counts = np.bincount(imap.owner[imap.owner >= 0], minlength=imap.next_id + 1)
    runs = [i for i, inst in imap.instances.items() if inst.label == "pipe" and counts[i] >= s.min_run_points]
    devices = [i for i, inst in imap.instances.items() if inst.label == "valve" and counts[i] >= 3]
    axes = {r: pipe_axis(xyz[imap.points_of(r)]) for r in runs}
    unnamed = [i for i, inst in imap.instances.items() if inst.label == "unknown"]
    free = np.nonzero((imap.owner < 0) | np.isin(imap.owner, unnamed))[0]
    if len(planes) and len(free):
        free = free[plane_distance(xyz[free], planes) > s.surface_m]
    out: list[dict] = []
    for v in devices:
        body = xyz[imap.points_of(v)]
        centre = body.mean(0)
        for r in runs:
            c, d, t0, t1, radius = axes[r]
            tc = float((centre - c) @ d)
            if np.linalg.norm(centre - c - tc * d) > radius + s.on_axis_m or t0 <= tc <= t1:
                continue
            sign = 1.0 if tc > t1 else -1.0
            edge = float(((body - c) @ d * sign).max())
            rel = xyz[free] - c
            t = rel @ d * sign
            near = (np.linalg.norm(rel - np.outer(rel @ d, d), axis=1) <= radius + s.tol_m) & (t > edge) & (
                t <= edge + s.max_m)
            idx, t = free[near], t[near]
            order = np.argsort(t)
            idx, t = idx[order], t[order]
            if not len(t) or t[0] - edge > s.start_m:
                continue
            gaps = np.nonzero(np.diff(t) > s.step_m)[0]
            n = int(gaps[0]) + 1 if len(gaps) else len(t)
            hits = wall_crossings(xyz, walls, c + sign * edge * d, c + sign * t[n - 1] * d, radius)
            if hits:
                n = int(np.searchsorted(t, edge + hits[0] * (t[n - 1] - edge)))
            elif float(plane_distance(xyz[idx[n - 1]][None], walls)[0]) > s.wall_m:
                continue
            if n < s.min_points:
                continue
            new = imap.split_off(r, idx[:n])
            out.append({"run": int(r), "device": int(v), "pipe": int(new), "points": n})
            free = np.setdiff1d(free, idx[:n])
    return out


@dataclass(frozen=True)
class EntrySettings:
    """Thresholds of the elbow by which a run along a wall turns into it (metres unless said)."""

    min_run_points: int = 15
    """Runs looked at have at least this many points."""
    level_max_dz: float = 0.25
    """A run laid level: the largest vertical component of its unit axis (a riser's top enters the ceiling)..."""
    parallel_cos: float = 0.15
    """...along a wall: its axis within asin(this) of the wall's plane..."""
    standoff_m: float = 0.08
    """...and its axis at most its radius + this off the wall's face."""
    end_m: float = 0.02
    """The elbow's points lie within the run's radius + this of the run's end along its axis..."""
    off_m: float = 0.008
    """...more than the run's radius + this off its axis, on the wall's side of it (the bend behind the run, not
    the run's own face)..."""
    beside_m: float = 0.012
    """...within the run's radius + this of the axis' plane square to the wall (the bend's height)..."""
    face_m: float = 0.008
    """...and this far off the wall's face at least (a point on the face is the wall's, out to its range noise)."""
    clear_m: float = 0.08
    """The run meets another pipe at its other end (its riser: another pipe's point within its radius + this of
    the end) and none at this one (a run ending on a tee or elbow of another run)."""
    max_points: int = 4
    """Most points of an elbow into the wall: more is something else standing there."""


def wall_entries(imap, xyz: np.ndarray, planes: np.ndarray, s: EntrySettings = EntrySettings()) -> list[dict]:
    """The elbow by which a run laid along a wall (its axis parallel to the wall within its radius + standoff_m of
    the face) turns into it at an end where no other pipe meets it: the scan points in the gap between the run's
    end and the wall (`EntrySettings`), that the run, nobody, an unknown or a wall instance holds, 1 to max_points
    of them. planes (P, 4) the site planes, unit normals; xyz (N, 3) metres. Each is {run, points (index array),
    wall (4,)}; nothing is changed."""
    from scipy.spatial import cKDTree

    planes = np.asarray(planes, float).reshape(-1, 4)
    walls = wall_planes(planes)
    if not len(walls):
        return []
    owner = imap.owner
    counts = np.bincount(owner[owner >= 0], minlength=imap.next_id + 1)
    pipes = [i for i, inst in imap.instances.items() if inst.label == "pipe"]
    ok = (owner < 0) | np.isin(owner, [i for i, inst in imap.instances.items() if inst.label in ("unknown", "wall")])
    tree = cKDTree(xyz)
    out: list[dict] = []
    taken = np.zeros(len(xyz), bool)
    for r in sorted(i for i in pipes if counts[i] >= s.min_run_points):
        c, d, t0, t1, radius = pipe_axis(xyz[imap.points_of(r)])
        if abs(float(d[2])) > s.level_max_dz:
            continue
        others = [i for i in pipes if i != r]
        near = [np.asarray(tree.query_ball_point(c + t * d, radius + s.clear_m), int) for t in (t0, t1)]
        met = [bool(np.isin(owner[k], others).any()) for k in near]
        for w in walls:
            n, off = w[:3], float(w[:3] @ c + w[3])
            if abs(float(n @ d)) > s.parallel_cos or not radius < abs(off) <= radius + s.standoff_m:
                continue
            inward = -np.sign(off) * n
            side = np.cross(d, n)
            side /= max(float(np.linalg.norm(side)), 1e-9)
            for k, t_end in enumerate((t0, t1)):
                if met[k] or not met[1 - k]:
                    continue
                e = c + t_end * d
                cand = near[k][(ok[near[k]] | (owner[near[k]] == r)) & ~taken[near[k]]]
                rel = xyz[cand] - e
                into, gap = rel @ inward, abs(float(n @ e + w[3]))
                idx = cand[(np.abs(rel @ d) <= radius + s.end_m) & (into > radius + s.off_m)
                           & (into <= gap - s.face_m) & (np.abs(rel @ side) <= radius + s.beside_m)]
                if 1 <= len(idx) <= s.max_points:
                    taken[idx] = True
                    out.append({"run": int(r), "points": idx, "wall": w})
    return out
