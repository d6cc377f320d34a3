"""The pipe on the far side of an inline device: a main's last stretch between its valve and the wall it enters,
scanned so thinly that no mask kept it, read from the free or unnamed scan points on the run's axis beyond the
device."""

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
