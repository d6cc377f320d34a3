"""Re-cut instances by their scan geometry: pipes into straight joint-to-joint runs, partitions into single plates,
as an as-built model counts them."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .lifting import Evidence, Instance, fit_axis, fit_plane, pipe_axis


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
    bend_deg: float = 30.0
    """Runs meeting at a smaller angle are one straight run, not a bend."""
    iterations: int = 200
    attach_m: float = 0.15
    """Leftover points (fittings, collars, clamps) within this of a run join it."""
    surface_m: float = 0.02
    """A run whose points lie this close (median) to a wall, floor or ceiling plane is a stripe of that surface."""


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
    while len(left) >= s.min_points and len(runs) < s.max_runs:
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
            break
        runs.append(left[best])
        left = np.delete(left, best)
    return runs


def cut_at_tees(points: np.ndarray, runs: list[np.ndarray], s: RunSettings) -> list[np.ndarray]:
    """Runs cut where another, non-parallel run ends beside them mid-way (a tee): a pipe segment goes from joint
    to joint. (N, 3) metre points; runs are index arrays into them."""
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
            for end in (cj + tj.min() * dj, cj + tj.max() * dj):
                u = float((end - c) @ d)
                if np.linalg.norm(end - c - u * d) <= s.tol_m + s.gap_m and t.min() + s.gap_m < u < t.max() - s.gap_m:
                    cuts.append(u)
        piece = np.searchsorted(np.sort(cuts), t)
        out.extend(r[piece == q] for q in np.unique(piece))
    return out


def absorb_pipe_pieces(imap, xyz: np.ndarray, *, max_points: int = 30, tol_m: float = 0.03, extend_m: float = 0.2,
                       share: float = 0.8) -> list[tuple[int, int]]:
    """Join small pipe pieces (under max_points, smallest first) to the larger pipe run whose axis holds them: at
    least `share` of the piece's points within the run's radius + tol_m of its axis and within extend_m beyond its
    ends (a stretch of one pipe that a mask or a re-cut left on its own). xyz (N, 3) metres; returns (run, piece)
    pairs."""
    pipes = [i for i, inst in imap.instances.items() if inst.label == "pipe"]
    size = {i: len(imap.points_of(i)) for i in pipes}
    axes = {}
    for i in pipes:
        if size[i] >= max_points:
            axes[i] = pipe_axis(xyz[imap.points_of(i)])
    joined = []
    for i in sorted((i for i in pipes if 0 < size[i] < max_points), key=lambda i: size[i]):
        idx = imap.points_of(i)
        rel_best, run = share, None
        for j, (c, d, t0, t1, radius) in axes.items():
            rel = xyz[idx] - c
            t = rel @ d
            near_axis = np.linalg.norm(rel - t[:, None] * d, axis=1) <= radius + tol_m
            on = near_axis & (t >= t0 - extend_m) & (t <= t1 + extend_m)
            if on.mean() >= rel_best:
                rel_best, run = float(on.mean()), j
        if run is not None:
            imap.owner[idx] = run
            imap.instances[run].evidence.extend(imap.instances[i].evidence)
            del imap.instances[i]
            joined.append((run, i))
    return joined


def plane_distance(p: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(N,) distance of (N, 3) points to the nearest of (P, 4) planes a·x + b·y + c·z + d = 0 (unit normals)."""
    if not len(planes):
        return np.full(len(p), np.inf)
    return np.abs(p @ planes[:, :3].T + planes[:, 3]).min(axis=1)


def recut_instances(imap, ids: list[int], idx: np.ndarray, pieces: list[np.ndarray], xyz: np.ndarray, *,
                    attach_m: float) -> list[dict]:
    """Give the scan points idx (K,) of the instances `ids` new owners: one instance per piece (index arrays into
    idx), with the evidence of the instances it took points from; the instance that gave a piece most of its
    points keeps its id for it. Points in no piece join the nearest piece within attach_m, else the nearest other
    instance within that distance (a wall a mask leaked onto), else nobody. xyz (N, 3) metres. Returns one record
    per piece: {"instance", "from", "points"}."""
    from scipy.spatial import cKDTree


    piece = np.full(len(idx), -1)
    for k, p in enumerate(pieces):
        piece[p] = k
    rest, taken = np.nonzero(piece < 0)[0], np.nonzero(piece >= 0)[0]
    if len(rest) and len(taken):
        dist, near = cKDTree(xyz[idx[taken]]).query(xyz[idx[rest]], k=1)
        close = dist <= attach_m
        piece[rest[close]] = piece[taken[near[close]]]
    old_owner = imap.owner[idx].copy()
    evidence = {i: imap.instances[i].evidence for i in ids}
    stray = idx[piece < 0]
    imap.owner[stray] = -1
    imap.strength[stray] = 0.0
    others = np.nonzero((imap.owner >= 0) & ~np.isin(imap.owner, ids))[0]
    if len(stray) and len(others):
        dist, near = cKDTree(xyz[others]).query(xyz[stray], k=1)
        close = dist <= attach_m
        imap.owner[stray[close]] = imap.owner[others[near[close]]]
    kept: set[int] = set()
    out = []
    for k in sorted(range(len(pieces)), key=lambda k: -int((piece == k).sum())):
        members = piece == k
        if not members.any():
            continue
        src, counts = np.unique(old_owner[members], return_counts=True)
        main = int(src[np.argmax(counts)])
        if main in kept:
            new = imap.next_id
            imap.next_id += 1
        else:
            new = main
            kept.add(main)
        imap.instances[new] = Instance(new, [Evidence(**e.to_dict()) for i in src.tolist() for e in evidence[i]])
        imap.owner[idx[members]] = new
        out.append({"instance": new, "from": [int(i) for i in src], "points": int(members.sum())})
    for i in ids:
        if i not in kept and not (imap.owner == i).any():
            del imap.instances[i]
    return out


def resegment_pipes(imap, xyz: np.ndarray, planes: np.ndarray | None = None, s: RunSettings = RunSettings()) -> list[dict]:
    """Re-cut the points of every pipe instance of an `InstanceMap` into straight runs cut at tees
    (`recut_instances`); xyz (N, 3) metres, planes (P, 4) the site's walls, floor and ceiling. Runs lying on one
    of those planes are stripes of the surface, not pipes."""
    planes = np.zeros((0, 4)) if planes is None else np.asarray(planes, float).reshape(-1, 4)
    ids = [i for i, inst in imap.instances.items() if inst.label == "pipe"]
    if not ids:
        return []
    idx = np.nonzero(np.isin(imap.owner, ids))[0]
    pts = xyz[idx]
    runs = [r for r in cut_at_tees(pts, straight_runs(pts, s), s)
            if len(r) >= s.min_points and float(np.median(plane_distance(pts[r], planes))) > s.surface_m]
    if not runs:
        return []
    return recut_instances(imap, ids, idx, runs, xyz, attach_m=s.attach_m)


def split_off_runs(imap, inst_id: int, xyz: np.ndarray, planes: np.ndarray, s: RunSettings = RunSettings(), *,
                   explained: float = 0.8, max_runs: int = 4, min_surface: float = 0.35) -> list[dict]:
    """Cut an instance that is a pipe run and a patch of the wall or ceiling behind it (a mask that leaked) into
    its straight runs: at most max_runs straight runs must explain `explained` of the points off the site's
    planes (P, 4) (a bowl or a box needs many more), and at least min_surface of the points must lie on a plane
    (a window's mullions or a door's frame, also straight bars, come with little of the wall). The
    surface points go to the nearest other instance close by, or to nobody; the runs keep the instance's evidence
    until they are labelled again. xyz (N, 3) metres; returns the records of `recut_instances`, [] when the
    instance is not such a run."""
    idx = imap.points_of(inst_id)
    off = np.nonzero(plane_distance(xyz[idx], np.asarray(planes, float).reshape(-1, 4)) > s.surface_m)[0]
    if len(off) < 2 * s.min_points or len(off) > (1.0 - min_surface) * len(idx):
        return []
    found = straight_runs(xyz[idx[off]], replace(s, max_runs=max_runs))
    runs = [off[r] for r in cut_at_tees(xyz[idx[off]], found, s) if len(r) >= s.min_points]
    if sum(len(r) for r in runs) < explained * len(off):
        return []
    return recut_instances(imap, [inst_id], idx, runs, xyz, attach_m=s.tol_m)


def drop_ends(imap, xyz: np.ndarray, ceiling_z: float, *, device_m: float = 0.07, hang_m: float = 0.6,
              free_m: float = 0.06, min_points: int = 6, max_share: float = 0.7) -> list[np.ndarray]:
    """The lower ends of drops, where a terminal device (a sprinkler head) should be: for every pipe instance of at
    least min_points that runs plumb (within about 25 degrees), reaches within hang_m of the ceiling and has no
    other instance's point within free_m below its lowest point, the points within device_m of that end (at least
    3, at most max_share of the instance). xyz (N, 3) metres (z up); index arrays."""
    from scipy.spatial import cKDTree

    others_all = np.nonzero(imap.owner >= 0)[0]
    tree = cKDTree(xyz[others_all]) if len(others_all) else None
    out = []
    for inst in imap.instances.values():
        idx = imap.points_of(inst.id)
        if inst.label != "pipe" or len(idx) < min_points or tree is None:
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


def split_off_fixtures(imap, inst_id: int, xyz: np.ndarray, planes: np.ndarray, *, surface_m: float = 0.02,
                       link_m: float = 0.08, min_points: int = 30) -> list[dict]:
    """Cut an instance that holds several fixtures apart (a row of basins and the wall between them, seen as one
    mask) into its parts: the points off the site's planes (P, 4) beyond surface_m, split where they lie farther
    than link_m apart; at least two parts of min_points are needed. The points on the planes go to the nearest
    other instance close by, or to nobody. xyz (N, 3) metres; returns the records of `recut_instances`, [] when
    the instance is one piece."""
    idx = imap.points_of(inst_id)
    off = np.nonzero(plane_distance(xyz[idx], np.asarray(planes, float).reshape(-1, 4)) > surface_m)[0]
    if len(off) < 2 * min_points:
        return []
    comp = connected_parts(xyz[idx[off]], link_m)
    ids, counts = np.unique(comp, return_counts=True)
    parts = [off[comp == k] for k, c in zip(ids, counts) if c >= min_points]
    if len(parts) < 2:
        return []
    return recut_instances(imap, [inst_id], idx, parts, xyz, attach_m=surface_m)


@dataclass(frozen=True)
class PlateSettings:
    """Thresholds of the plate decomposition (metres unless said)."""

    tol_m: float = 0.025
    """Largest distance of a plate's point from its plane: half the plate's thickness plus scan noise."""
    min_points: int = 30
    max_plates: int = 12
    link_m: float = 0.15
    """Points of one plate lie closer than this to each other; a larger gap separates two coplanar plates."""
    attach_m: float = 0.1
    seam_bin_m: float = 0.01
    """Strip width of the seam search across a plate."""
    seam_depth_m: float = 0.015
    """A point this far off its plate's plane lies in a seam (the end of a plate behind the joint)."""
    seam_max_m: float = 0.08
    """Widest seam: two coplanar plates butt with a narrow joint, a wider strip is a real opening."""
    seam_side_m: float = 0.1
    """Both plates beside a seam reach at least this far from it."""


def connected_parts(p: np.ndarray, link_m: float) -> np.ndarray:
    """Connected-component id (N,) of (N, 3) points linked when closer than link_m."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(link_m, output_type="ndarray")
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(p), len(p)))
    return connected_components(g, directed=False)[1]


def plates(points: np.ndarray, s: PlateSettings = PlateSettings()) -> list[np.ndarray]:
    """Single flat, connected plates in (N, 3) metre points: sequential RANSAC planes, each split into its
    connected parts; index arrays of at least s.min_points points."""
    from asbuilt.core.planes import ransac_plane

    left = np.arange(len(points))
    out: list[np.ndarray] = []
    for k in range(s.max_plates):
        if len(left) < s.min_points:
            break
        _, inl = ransac_plane(points[left], s.tol_m, seed=k)
        if len(inl) < s.min_points:
            break
        members = left[inl]
        comp = connected_parts(points[members], s.link_m)
        out.extend(members[comp == k] for k in np.unique(comp) if (comp == k).sum() >= s.min_points)
        left = np.delete(left, inl)
    return out


def cut_at_abutments(points: np.ndarray, pieces: list[np.ndarray], cutters: list[np.ndarray],
                     s: PlateSettings) -> list[np.ndarray]:
    """Plates cut where a perpendicular plate abuts them mid-way (a cubicle side meeting a row of fronts): a plate
    with points on both sides of the cutter's plane, beyond s.tol_m, that the cutter touches, is two plates.
    pieces index (N, 3) metre points; cutters are (K, 3) point arrays of plates (parallel ones, the piece
    itself included, never cut)."""
    from scipy.spatial import cKDTree

    out = list(pieces)
    for q in cutters:
        cq, nq = fit_plane(q)
        nxt = []
        for piece in out:
            p = points[piece]
            cp, np_ = fit_plane(p)
            side = (p - cq) @ nq
            near_q = q[np.abs((q - cp) @ np_) <= 2 * s.tol_m]
            if (abs(float(np_ @ nq)) > 0.3 or not len(near_q) or (side < -s.tol_m).sum() < s.min_points
                    or (side > s.tol_m).sum() < s.min_points
                    or float(cKDTree(p).query(near_q, k=1)[0].min()) > s.link_m):
                nxt.append(piece)
                continue
            nxt.extend([piece[side < 0], piece[side >= 0]])
        out = nxt
    return out


def _seam_cuts(u: np.ndarray, off: np.ndarray, s: PlateSettings, min_empty_m: float) -> list[float]:
    """Positions along an in-plane axis where a plate has a seam: a strip at most s.seam_max_m wide whose
    s.seam_bin_m bins have few points on the plane and together many off it (the scan sees into the joint), or
    that is empty over at least min_empty_m (wider than the scan's point spacing), between dense parts reaching
    s.seam_side_m on both sides. u (N,) metres along the axis, off (N,) bool: beyond s.seam_depth_m of the plane."""
    lo = float(u.min())
    nbin = int((float(u.max()) - lo) / s.seam_bin_m) + 1
    b = np.minimum(((u - lo) / s.seam_bin_m).astype(int), nbin - 1)
    total = np.bincount(b, minlength=nbin)
    on = np.bincount(b[~off], minlength=nbin)
    dense = float(np.median(on[on > 0])) if (on > 0).any() else 0.0
    if dense < 3:
        return []
    seam = on <= 0.25 * dense
    side = int(np.ceil(s.seam_side_m / s.seam_bin_m))
    cuts = []
    k = side
    while k < nbin - side:
        if not seam[k]:
            k += 1
            continue
        j = k
        while j < nbin and seam[j]:
            j += 1
        width = (j - k) * s.seam_bin_m
        seen_into = int((total[k:j] - on[k:j]).sum()) >= 0.3 * dense
        empty = width >= min_empty_m and on[k:j].max() <= 0.1 * dense
        flanked = (j <= nbin - side and on[k - side:k].sum() >= side * 0.5 * dense
                   and on[j:j + side].sum() >= side * 0.5 * dense)
        if width <= s.seam_max_m and (seen_into or empty) and flanked:
            cuts.append(lo + 0.5 * (k + j) * s.seam_bin_m)
        k = j
    return cuts


def plate_axes(n: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(2, 3) in-plane axes a plate's joints run along: level and plumb for an upright plate (z up), else the
    principal axes of its in-plane points flat (N, 3)."""
    level = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(level) > 0.45:
        level /= np.linalg.norm(level)
        return np.stack([level, np.cross(n, level)])
    return np.linalg.svd(flat - flat.mean(0), full_matrices=False)[2][:2]


def cut_at_seams(points: np.ndarray, pieces: list[np.ndarray], s: PlateSettings) -> list[np.ndarray]:
    """Plates cut at seams: two coplanar plates butted with a narrow joint (cubicle fronts in a row, the end of the
    side plate behind showing in the joint) scan as one plane with a strip that is empty or set back. Each piece's
    points are binned across both in-plane axes (`plate_axes`, `_seam_cuts`); the seam's own off-plane points are
    left out.
    pieces index (N, 3) metre points."""
    from scipy.spatial import cKDTree

    out = []
    for piece in pieces:
        p = points[piece]
        if len(p) < 2 * s.min_points:
            out.append(piece)
            continue
        c, n = fit_plane(p)
        rel = p - c
        d = rel @ n
        flat = rel - d[:, None] * n
        off = np.abs(d) > s.seam_depth_m
        spacing = float(np.median(cKDTree(flat[~off]).query(flat[~off], k=2)[0][:, 1])) if (~off).sum() > 2 else 0.0
        label = np.zeros(len(p), int)
        for axis in plate_axes(n, flat):
            u = flat @ axis
            cuts = _seam_cuts(u, off, s, max(3 * s.seam_bin_m, 3.0 * spacing))
            label = label * (len(cuts) + 1) + np.searchsorted(np.sort(cuts), u)
        if label.max() == 0:
            out.append(piece)
            continue
        for k in np.unique(label):
            members = (label == k) & ~off
            if members.sum() >= s.min_points:
                out.append(piece[members])
    return out


def seam_between(a: np.ndarray, b: np.ndarray, s: PlateSettings = PlateSettings()) -> bool:
    """Whether two coplanar plates' (N, 3) and (M, 3) metre points are parted by a seam (`cut_at_seams` on their
    union puts most of a and most of b in different pieces)."""
    both = np.vstack([a, b])
    pieces = cut_at_seams(both, [np.arange(len(both))], s)
    if len(pieces) < 2:
        return False
    owner = np.full(len(both), -1)
    for k, p in enumerate(pieces):
        owner[p] = k
    side_a, side_b = owner[: len(a)], owner[len(a):]
    if not (side_a >= 0).any() or not (side_b >= 0).any():
        return False
    return int(np.bincount(side_a[side_a >= 0]).argmax()) != int(np.bincount(side_b[side_b >= 0]).argmax())


def resegment_plates(imap, xyz: np.ndarray, label: str = "partition", s: PlateSettings = PlateSettings()) -> list[dict]:
    """Re-cut every `label` instance of an `InstanceMap` into single plates (`plates`, then `cut_at_abutments`
    against every other plate): a cubicle side and the front it meets, or two fronts side by side, are separate
    elements. Instances that are already one plate are left alone. xyz (N, 3) metres; returns the records of
    `recut_instances` for the cut ones."""
    ids = [i for i, inst in imap.instances.items() if inst.label == label]
    found = {}
    for inst_id in ids:
        idx = imap.points_of(inst_id)
        if len(idx) >= s.min_points:
            found[inst_id] = (idx, plates(xyz[idx], s) if len(idx) >= 2 * s.min_points else [np.arange(len(idx))])
    cutters = [xyz[idx[p]] for idx, pieces in found.values() for p in pieces if len(p) >= s.min_points]
    out: list[dict] = []
    for inst_id, (idx, pieces) in found.items():
        pieces = cut_at_seams(xyz[idx], cut_at_abutments(xyz[idx], pieces, cutters, s), s)
        pieces = [p for p in pieces if len(p) >= s.min_points]
        if len(pieces) >= 2:
            out.extend(recut_instances(imap, [inst_id], idx, pieces, xyz, attach_m=s.attach_m))
    return out
