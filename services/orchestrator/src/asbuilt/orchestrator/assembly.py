"""Parts of one window, door or luminaire joined: frame members, mullions, handles, vision panels and diffuser edges
that separate masks saw as pieces of their own (labelled unknown, pipe, valve, vent, window) belong to the window,
door or luminaire whose plane and outline hold them; a window gives the wall face around its opening back."""

from __future__ import annotations

import numpy as np

from asbuilt.core.planes import ransac_plane

from .lifting import fit_plane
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
    in its plane, touching it (within touch_m) and spanning together no more than a host can. A part with the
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
        _, inl = ransac_plane(own, 0.02)
        c, n = fit_plane(own[inl]) if len(inl) >= 3 else fit_plane(own)
        rel = own - c
        axes = plate_axes(n, rel - np.outer(rel @ n, n))
        uv = rel @ axes.T
        lo, hi = uv.min(0) - grow_m, uv.max(0) + grow_m
        d_lo, d_hi = np.percentile(rel @ n, [2.0, 98.0]) + [-tol_m, tol_m]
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
                                               and _beside(xyz, imap.points_of(h), idx, uv[in_plane], lo, hi,
                                                           BESIDE_SIZE_M[host], touch_m, grow_m)):
                continue
            imap.owner[idx] = h
            if imap.instances[o].label == host:
                imap.instances[h].evidence.extend(imap.instances[o].evidence)
            del imap.instances[o]
            joined.append((h, o))
    return joined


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


def _named(inst, weak_below: float) -> str:
    """An instance's label, or 'unknown' when its probability is under weak_below."""
    return inst.label if inst.probability >= weak_below else "unknown"


def trim_to_opening(imap, xyz: np.ndarray, planes: np.ndarray, *, face_m: float = 0.02, recess_m: float = 0.04,
                    grow_m: float = 0.03, reach_m: float = 0.1, min_recessed: int = 10) -> dict[int, int]:
    """A window is its opening (glazing, frame, reveals and sill, set back from the wall's face): the points of a
    window instance that lie on the face of the wall plane (P, 4) it sits in (within face_m) outside the outline of
    its recessed points (beyond recess_m from that face, grown by grow_m) go back to the nearest wall instance
    within reach_m, or to nobody. xyz (N, 3) metres; returns {window id: points given back}."""
    from scipy.spatial import cKDTree

    planes = np.asarray(planes, float).reshape(-1, 4)
    walls = np.nonzero(np.isin(imap.owner, [i for i, inst in imap.instances.items() if inst.label == "wall"]))[0]
    tree = cKDTree(xyz[walls]) if len(walls) else None
    out: dict[int, int] = {}
    for i in [i for i, inst in imap.instances.items() if inst.label == "window"]:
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
        owner = np.full(len(back), -1)
        if tree is not None:
            d, j = tree.query(xyz[back], k=1)
            owner[d <= reach_m] = imap.owner[walls[j[d <= reach_m]]]
        imap.owner[back] = owner
        out[i] = int(len(back))
    return out
