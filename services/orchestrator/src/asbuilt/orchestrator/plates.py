"""Partition instances re-cut into single plates: connected parts of one plane, cut where another plate abuts
them and at the seams between coplanar fronts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lifting import fit_plane
from .recut import connected_parts, recut_instances

ACROSS_COS = float(np.cos(np.deg2rad(30.0)))
"""Two plates whose unit normals' dot product is under this (in magnitude) stand across each other."""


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
    """Widest seam: two coplanar plates butt with a narrow joint, a wider strip is a real opening. A strip the scan
    sees into is as wide as the points seen in it (the sparse scan columns of the plates beside it do not count)."""
    seam_side_m: float = 0.1
    """Both plates beside a seam reach at least this far from it."""
    seam_behind_m: float = 0.06
    """Scan points of other instances this close to a plate's plane (beyond seam_depth_m), inside its outline, may
    be the end of the plate behind a joint, seen through it."""
    seam_min_points: int = 5
    """Fewest points seen into a seam."""
    edge_min_m: float = 0.8
    """Shortest edge of a plate seen end-on standing off another plate's face (a cubicle side behind a front: the
    scan sees only its end, a plumb line of points 2 cm off the front's plane)."""
    edge_width_m: float = 0.02
    """Widest spread (standard deviation across the line, m) of such an edge's points."""
    edge_min_points: int = 15
    edge_reach_m: float = 0.01
    """Points of the piece on the edge's side this close to its line join it (its points that scan noise brought
    within seam_depth_m of the plane)."""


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


def standing_plates(points: np.ndarray, planes: np.ndarray, *, min_points: int = 100, upright_nz: float = 0.2,
                    on_plane_m: float = 0.02, whole: float = 0.8) -> list[np.ndarray]:
    """The upright plates (`plates`, index arrays into the (N, 3) metre points, min_points each) standing off
    every site plane (P, 4) (median distance over on_plane_m) when the points are more than one plate: two or more
    of them, or one holding under `whole` of the points (a mask over a cubicle row's corner: two fronts and the
    side behind them). [] when the points are one plate or none."""
    from .recut import plane_distance

    planes = np.asarray(planes, float).reshape(-1, 4)
    found = []
    for q in plates(points, PlateSettings(min_points=min_points)):
        n = fit_plane(points[q])[1]
        if abs(float(n[2])) < upright_nz and float(np.median(plane_distance(points[q], planes))) > on_plane_m:
            found.append(q)
    if len(found) >= 2 or (found and len(found[0]) < whole * len(points)):
        return found
    return []


def hidden_plates(means: np.ndarray, normals: np.ndarray, xyz: np.ndarray, around: np.ndarray, *,
                  margin_m: float = 0.5, hidden_m: float = 0.03, upright: float = 0.3,
                  min_gaussians: int = 60) -> list[np.ndarray]:
    """Plates the splat holds and the scan did not see (a cubicle side behind a row of fronts, every scan ray
    stopped by the fronts): the splat's Gaussian means (M, 3) with unit normals (M, 3), both in the cloud frame,
    inside the box of the (K, 3) `around` points grown by margin_m, upright (|normal_z| < upright) and farther
    than hidden_m from every (N, 3) scan point xyz, cut into `plates` of at least min_gaussians whose plane is
    upright too (upright Gaussians scattered through a cubicle at one height lie in a level plane that would cut
    every front across). Metres; returns (G, 3) arrays of Gaussian means, one per plate."""
    from scipy.spatial import cKDTree

    if not len(around) or not len(means):
        return []
    near = ((means >= around.min(0) - margin_m) & (means <= around.max(0) + margin_m)).all(1)
    cand = np.nonzero(near & (np.abs(normals[:, 2]) < upright))[0]
    if len(cand) < min_gaussians:
        return []
    hid = cand[cKDTree(xyz).query(means[cand], k=1)[0] > hidden_m]
    if len(hid) < min_gaussians:
        return []
    found = [means[hid[q]] for q in plates(means[hid], PlateSettings(min_points=min_gaussians))]
    return [g for g in found if abs(float(fit_plane(g)[1][2])) < upright]


def cut_at_abutments(points: np.ndarray, pieces: list[np.ndarray], cutters: list[np.ndarray],
                     s: PlateSettings, *, lines: bool = False) -> list[np.ndarray]:
    """Plates cut where a perpendicular plate abuts them mid-way (a cubicle side meeting a row of fronts): a plate
    with points on both sides of the cutter's plane, beyond s.tol_m, that the cutter touches, is two plates. With
    `lines`, a cutter that is a line (under s.tol_m across: the end of a side seen end-on in the joint between two
    fronts) has no plane of its own; it stands across a piece that is no line itself, in the plane through the
    line square to the piece. pieces index (N, 3) metre points; cutters are (K, 3) point arrays of plates
    (parallel ones, the piece itself included, never cut)."""
    from scipy.spatial import cKDTree

    out = list(pieces)
    for q in cutters:
        if len(q) < 3:
            continue
        cq, nq = fit_plane(q)
        line = _line_of(q, s.tol_m) if lines else None
        nxt = []
        for piece in out:
            p = points[piece]
            cp, np_ = fit_plane(p)
            if line is not None:
                if _line_of(p, s.tol_m) is not None:
                    nxt.append(piece)
                    continue
                across = np.cross(line, np_)
                if np.linalg.norm(across) < 0.5:
                    nxt.append(piece)
                    continue
                nq = across / np.linalg.norm(across)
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


def _line_of(q: np.ndarray, width_m: float) -> np.ndarray | None:
    """Unit direction (3,) of (K, 3) metre points that form a line (their spread across it, RMS, under width_m /
    2), else None."""
    _, sv, vt = np.linalg.svd(q - q.mean(axis=0), full_matrices=False)
    return vt[0] if sv[1] / np.sqrt(len(q)) < 0.5 * width_m else None


def _seam_cuts(u: np.ndarray, off: np.ndarray, s: PlateSettings,
               min_empty_m: float) -> list[tuple[float, tuple[float, float] | None]]:
    """Seams along an in-plane axis of a plate: a strip at most s.seam_max_m wide whose s.seam_bin_m bins have
    few points on the plane and, with the bin on either side, many off it, more densely than the plate beside it
    (the scan sees into the joint), or that is empty over at least min_empty_m (wider than the scan's point
    spacing), between dense parts reaching s.seam_side_m on both sides. u (N,) metres along the axis, off (N,)
    bool: beyond s.seam_depth_m of the plane. Returns (position, span of the points seen in the joint or None for
    an empty strip) per seam, in metres along the axis, and the `_edge_strips` (position None)."""
    lo = float(u.min())
    nbin = int((float(u.max()) - lo) / s.seam_bin_m) + 1
    b = np.minimum(((u - lo) / s.seam_bin_m).astype(int), nbin - 1)
    on = np.bincount(b[~off], minlength=nbin)
    behind = np.bincount(b[off], minlength=nbin)
    dense = float(np.median(on[on > 0])) if (on > 0).any() else 0.0
    if dense < 3:
        return []
    seam = on <= 0.25 * dense
    mean = float(on.mean())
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
        a, e = k - 1, min(j + 1, nbin)
        beside = float(behind[a - side:a].sum() + behind[e:e + side].sum()) / (2 * side)
        joint = _seen_in(behind, a, e, dense, s)
        seen_into = (joint is not None and float(behind[a:e].sum()) / (e - a) >= 3.0 * beside
                     and (joint[1] - joint[0]) * s.seam_bin_m <= s.seam_max_m)
        empty = s.seam_max_m >= width >= min_empty_m and on[k:j].max() <= 0.1 * dense
        flanked = (j <= nbin - side and on[k - side:k].sum() >= side * 0.5 * mean
                   and on[j:j + side].sum() >= side * 0.5 * mean)
        if (seen_into or empty) and flanked:
            at = 0.5 * (joint[0] + joint[1]) if seen_into else 0.5 * (k + j)
            span = (lo + joint[0] * s.seam_bin_m, lo + joint[1] * s.seam_bin_m) if seen_into else None
            cuts.append((lo + at * s.seam_bin_m, span))
        k = j
    return cuts + _edge_strips(on, behind, seam, dense, mean, lo, s)


def _edge_strips(on: np.ndarray, behind: np.ndarray, seam: np.ndarray, dense: float, mean: float, lo: float,
                 s: PlateSettings) -> list[tuple[None, tuple[float, float]]]:
    """Strips set back beside either edge of a plate (the end of a cubicle side behind the last front of a row):
    a run of bins at the edge with few points on the plane and, with the first bin of the plate, many off it, at
    least two bins and at most s.seam_max_m wide, beside a dense part reaching s.seam_side_m. Bin counts on and
    behind, seam (on is sparse), dense and mean as in `_seam_cuts`. Returns (None, span in metres) per strip: no
    cut, only the points seen there."""
    side = int(np.ceil(s.seam_side_m / s.seam_bin_m))
    nbin = len(on)
    j = 0
    while j < nbin and seam[j]:
        j += 1
    k = nbin
    while k > 0 and seam[k - 1]:
        k -= 1
    out = []
    for run, (a, e), inner in (((0, j), (0, min(j + 1, nbin)), on[j:j + side]),
                               ((k, nbin), (max(k - 1, 0), nbin), on[max(k - side, 0):k])):
        joint = _seen_in(behind, a, e, dense, s)
        if run[0] == run[1] or joint is None or len(inner) < side or inner.sum() < side * 0.5 * mean:
            continue
        if 2 <= joint[1] - joint[0] and (joint[1] - joint[0]) * s.seam_bin_m <= s.seam_max_m:
            out.append((None, (lo + joint[0] * s.seam_bin_m, lo + joint[1] * s.seam_bin_m)))
    return out


def _seen_in(behind: np.ndarray, a: int, e: int, dense: float, s: PlateSettings) -> tuple[int, int] | None:
    """Bins [first, last + 1) within [a, e) that hold the off-plane points (counts behind) when there are at least
    max(0.3 dense, s.seam_min_points) of them there, else None."""
    hit = a + np.nonzero(behind[a:e])[0]
    if not len(hit) or float(behind[a:e].sum()) < max(0.3 * dense, s.seam_min_points):
        return None
    return int(hit[0]), int(hit[-1]) + 1


def plate_axes(n: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(2, 3) in-plane axes a plate's joints run along: level and plumb for an upright plate (z up), else the
    principal axes of its in-plane points flat (N, 3)."""
    level = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(level) > 0.45:
        level /= np.linalg.norm(level)
        return np.stack([level, np.cross(n, level)])
    return np.linalg.svd(flat - flat.mean(0), full_matrices=False)[2][:2]


def _seen_beside(context: np.ndarray | None, c: np.ndarray, n: np.ndarray, flat: np.ndarray,
                 s: PlateSettings) -> np.ndarray:
    """(K, 3) in-plane offsets from c of the context points (M, 3) that `_near_plane_behind` finds."""
    if context is None or not len(context):
        return np.zeros((0, 3))
    rel = context[_near_plane_behind(context, c, n, flat, s)] - c
    return rel - (rel @ n)[:, None] * n


def _near_plane_behind(points: np.ndarray, c: np.ndarray, n: np.ndarray, flat: np.ndarray,
                       s: PlateSettings) -> np.ndarray:
    """(N,) bool: which (N, 3) points lie inside the outline (bounding box) of a plate's in-plane offsets flat
    (K, 3) and beyond s.seam_depth_m but within s.seam_behind_m of its plane (centre c, unit normal n)."""
    rel = points - c
    d = rel @ n
    fc = rel - d[:, None] * n
    inside = (fc >= flat.min(0) - 1e-9).all(1) & (fc <= flat.max(0) + 1e-9).all(1)
    return inside & (np.abs(d) > s.seam_depth_m) & (np.abs(d) <= s.seam_behind_m)


def proud_edges(p: np.ndarray, d: np.ndarray, off: np.ndarray, s: PlateSettings) -> list[np.ndarray]:
    """Edges of other plates seen end-on against a plate: connected parts (s.link_m) of its points p (N, 3) lying
    off its plane on one side (off, (N,) bool; d (N,) signed distances) that are straight lines at least
    s.edge_min_m long and at most s.edge_width_m across, of s.edge_min_points or more, with the points on that side
    within s.edge_reach_m of the line. Index arrays into p."""
    out = []
    for side in (d > 0, d < 0):
        cand = np.nonzero(off & side)[0]
        if len(cand) < s.edge_min_points:
            continue
        comp = connected_parts(p[cand], s.link_m)
        for k in np.unique(comp):
            m = cand[comp == k]
            if len(m) < s.edge_min_points:
                continue
            centre = p[m].mean(0)
            q = p[m] - centre
            axes = np.linalg.svd(q, full_matrices=False)[2]
            if float(np.ptp(q @ axes[0])) < s.edge_min_m or float((q @ axes[1]).std()) > s.edge_width_m:
                continue
            rel = p - centre
            across = rel - (rel @ axes[0])[:, None] * axes[0]
            near = (np.linalg.norm(across, axis=1) <= s.edge_reach_m) & side
            near[m] = True
            out.append(np.nonzero(near)[0])
    return out


def cut_at_seams(points: np.ndarray, pieces: list[np.ndarray], s: PlateSettings,
                 context: np.ndarray | None = None) -> list[np.ndarray]:
    """`seam_pieces`, the plates and the ends behind joints in one list."""
    cut, ends = seam_pieces(points, pieces, s, context)
    return cut + ends


def seam_pieces(points: np.ndarray, pieces: list[np.ndarray], s: PlateSettings,
                context: np.ndarray | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Plates cut at seams: two coplanar plates butted with a narrow joint (cubicle fronts in a row, the end of the
    side plate behind showing in the joint) scan as one plane with a strip that is empty or set back. Each piece's
    points are binned across both in-plane axes (`plate_axes`, `_seam_cuts`). The points set back in a joint, of
    the piece or of a piece parallel to it, are a plate of their own (the end of the plate behind) when there are
    s.min_points of them, else they are left out. context (M, 3), other scan points near the plates: those inside
    a piece's outline within s.seam_behind_m of its plane count as seen into a seam too (the side plate's end that
    a mask gave to the side). The edges of other plates seen end-on off a piece's face (`proud_edges`) that no
    joint took are ends too; ends within s.link_m of each other are one (the two scan columns of one plate's end).
    pieces index (N, 3) metre points; returns (plates, ends behind joints and edges)."""
    from scipy.spatial import cKDTree

    normals = [fit_plane(points[q])[1] if len(q) >= 3 else np.zeros(3) for q in pieces]
    out, ends = [], []
    taken = np.zeros(len(points), bool)
    for piece, n in zip(pieces, normals):
        p = points[piece]
        if len(p) < 2 * s.min_points:
            out.append((piece, True))
            continue
        c = p.mean(0)
        rel = p - c
        d = rel @ n
        flat = rel - d[:, None] * n
        off = np.abs(d) > s.seam_depth_m
        seen = _seen_beside(context, c, n, flat, s)
        spacing = float(np.median(cKDTree(flat[~off]).query(flat[~off], k=2)[0][:, 1])) if (~off).sum() > 2 else 0.0
        parallel = np.concatenate([q for q, m in zip(pieces, normals) if abs(float(m @ n)) >= 0.9])
        behind = parallel[_near_plane_behind(points[parallel], c, n, flat, s)]
        label = np.zeros(len(p), int)
        for axis in plate_axes(n, flat):
            u = flat @ axis
            cuts = _seam_cuts(np.r_[u, seen @ axis], np.r_[off, np.ones(len(seen), bool)], s,
                              max(3 * s.seam_bin_m, 3.0 * spacing))
            at = np.sort([at for at, _ in cuts if at is not None])
            label = label * (len(at) + 1) + np.searchsorted(at, u)
            ub = (points[behind] - c) @ axis
            for _, span in cuts:
                joint = behind[(ub >= span[0]) & (ub <= span[1]) & ~taken[behind]] if span else behind[:0]
                if len(joint) >= s.min_points:
                    taken[joint] = True
                    ends.append(joint)
        for edge in proud_edges(p, d, off & ~taken[piece], s):
            edge = piece[edge[~taken[piece[edge]]]]
            if len(edge) < s.edge_min_points:
                continue
            taken[edge] = True
            ends.append(edge)
        if label.max() == 0:
            out.append((piece, True))
            continue
        out.extend((piece[(label == k) & ~off], False) for k in np.unique(label))
    kept = ((piece[~taken[piece]], whole) for piece, whole in out)
    plates_kept = [q for q, whole in kept if len(q) >= s.min_points or (whole and len(q))]
    return plates_kept, join_touching(points, ends, s.link_m)


def join_touching(points: np.ndarray, ends: list[np.ndarray], link_m: float) -> list[np.ndarray]:
    """Ends (index arrays into (N, 3) metre points) that come within link_m of each other joined into one, through
    any chain of them: the two scan columns of one plate's end seen in a joint, or an edge beside the part of it a
    joint took."""
    from scipy.spatial import cKDTree

    out: list[np.ndarray] = []
    for e in ends:
        tree = cKDTree(points[e])
        near = [k for k, o in enumerate(out) if float(tree.query(points[o], k=1)[0].min()) <= link_m]
        if near:
            out[near[0]] = np.concatenate([out[k] for k in near] + [e])
            for k in reversed(near[1:]):
                del out[k]
        else:
            out.append(e)
    return out


def seam_between(a: np.ndarray, b: np.ndarray, s: PlateSettings = PlateSettings(), *,
                 context: np.ndarray | None = None, cutters: list[np.ndarray] = ()) -> bool:
    """Whether two coplanar plates' (N, 3) and (M, 3) metre points are parted by a seam or by a plate abutting
    them (`cut_at_abutments` against the cutters' point arrays, a side's end seen as a line in the joint among
    them, then `cut_at_seams` with the context points, on their union, put most of a and most of b in different
    pieces)."""
    both = np.vstack([a, b])
    pieces = cut_at_seams(both, cut_at_abutments(both, [np.arange(len(both))], list(cutters), s, lines=True), s,
                          context)
    if len(pieces) < 2:
        return False
    owner = np.full(len(both), -1)
    for k, p in enumerate(pieces):
        owner[p] = k
    side_a, side_b = owner[: len(a)], owner[len(a):]
    if not (side_a >= 0).any() or not (side_b >= 0).any():
        return False
    return int(np.bincount(side_a[side_a >= 0]).argmax()) != int(np.bincount(side_b[side_b >= 0]).argmax())


def near_box(xyz: np.ndarray, p: np.ndarray, margin_m: float) -> np.ndarray:
    """(N,) bool: which of the (N, 3) points lie in the axis-aligned box of the (K, 3) points p grown by margin_m."""
    return ((xyz >= p.min(0) - margin_m) & (xyz <= p.max(0) + margin_m)).all(1)


def _plate_behind(end: np.ndarray, plates_: list[np.ndarray], s: PlateSettings, front: np.ndarray) -> int | None:
    """Which of the plates_ ((M, 3) point arrays) an end strip (K, 3) belongs to: the first whose points come
    within s.attach_m of it and whose plane holds it (median distance within 2 s.tol_m; the 2-3 cm end of a
    cubicle side lies in the side's plane) and stands across the plate it was seen against (unit normal front:
    normals more than 30° apart; the next front of a row holds the strip's line in its plane too). Returns its
    position in plates_, or None."""
    from scipy.spatial import cKDTree

    for k, q in enumerate(plates_):
        if float(cKDTree(q).query(end, k=1)[0].min()) > s.attach_m:
            continue
        c, n = fit_plane(q)
        if abs(float(n @ front)) < ACROSS_COS and float(np.median(np.abs((end - c) @ n))) <= 2 * s.tol_m:
            return k
    return None


def resegment_plates(imap, xyz: np.ndarray, label: str = "partition", s: PlateSettings = PlateSettings(),
                     hidden: list[np.ndarray] = ()) -> list[dict]:
    """Re-cut every `label` instance of an `InstanceMap` into single plates (`plates`, then `cut_at_abutments`
    against every other plate, then `seam_pieces`): a cubicle side and the front it meets, or two fronts side by
    side, are separate elements. The end of a plate seen in a joint goes to that plate when another instance holds
    it (`_plate_behind`), else it is a plate of its own. Instances that are already one plate are left alone. xyz
    (N, 3) metres; hidden are (K, 3) point arrays of plates the scan did not see (`hidden_plates`), cutters too.
    Returns the records of `recut_instances` for the cut ones."""
    ids = [i for i, inst in imap.instances.items() if inst.label == label]
    found = {}
    for inst_id in ids:
        idx = imap.points_of(inst_id)
        if len(idx) >= s.min_points:
            found[inst_id] = (idx, plates(xyz[idx], s) if len(idx) >= 2 * s.min_points else [np.arange(len(idx))])
    owned = [(i, idx[p]) for i, (idx, pieces) in found.items() for p in pieces if len(p) >= s.min_points]
    cutters = [xyz[q] for _, q in owned] + list(hidden)
    out: list[dict] = []
    handed: list[tuple[np.ndarray, int]] = []
    for inst_id, (idx, pieces) in found.items():
        context = xyz[near_box(xyz, xyz[idx], s.seam_behind_m) & (imap.owner != inst_id)]
        pieces, ends = seam_pieces(xyz[idx], cut_at_abutments(xyz[idx], pieces, cutters, s), s, context)
        others = [(i, q) for i, q in owned if i != inst_id]
        front = fit_plane(xyz[idx])[1]
        for end in ends:
            k = _plate_behind(xyz[idx[end]], [xyz[q] for _, q in others], s, front)
            if k is None:
                pieces.append(end)
            else:
                handed.append((idx[end], int(others[k][1][0])))
        pieces = [p for p in pieces if len(p) >= s.min_points]
        if len(pieces) >= 2:
            out.extend(recut_instances(imap, [inst_id], idx, pieces, xyz, attach_m=s.attach_m))
    for points, anchor in handed:
        imap.owner[points] = imap.owner[anchor]
    return out


def two_faces(a: np.ndarray, b: np.ndarray, *, thick_m: tuple[float, float] = (0.01, 0.04), angle_deg: float = 10.0,
              min_width_m: float = 0.1, share: float = 0.8) -> bool:
    """Whether two pieces' (N, 3) and (M, 3) metre points are the two faces of one plate, each seen from its own
    side over part of it (a urinal screen between two bowls): parallel planes thick_m apart, each piece at least
    min_width_m wide along the plate, their heights overlapping over `share` of the lower one's, and no gap along
    the plate between them wider than min_width_m. The end of a plate behind a joint is narrower; two plates of a
    row are coplanar."""
    ca, na = fit_plane(a)
    cb, nb = fit_plane(b)
    if abs(float(na @ nb)) < np.cos(np.deg2rad(angle_deg)) or abs(float(na[2])) > 0.3:
        return False
    if not thick_m[0] <= abs(float((cb - ca) @ na)) <= thick_m[1]:
        return False
    u = np.cross([0.0, 0.0, 1.0], na)
    u /= np.linalg.norm(u)
    ua, ub = (a - ca) @ u, (b - ca) @ u
    (a0, a1), (b0, b1) = np.percentile(ua, [2, 98]), np.percentile(ub, [2, 98])
    if min(a1 - a0, b1 - b0) < min_width_m or max(a0, b0) - min(a1, b1) > min_width_m:
        return False
    (za0, za1), (zb0, zb1) = np.percentile(a[:, 2], [2, 98]), np.percentile(b[:, 2], [2, 98])
    return min(za1, zb1) - max(za0, zb0) >= share * min(za1 - za0, zb1 - zb0)


def bars_in_plates(imap, xyz: np.ndarray, *, label: str = "pipe", plate: str = "partition", in_plane_m: float = 0.03,
                   touch_m: float = 0.06, share: float = 0.9, min_points: int = 30) -> list[tuple[int, int]]:
    """`label` instances lying in the plane of a `plate` instance and touching it go to that plate: a strip of a
    urinal screen seen at a grazing angle scans as an upright bar, which a mask names a pipe. A bar is in the
    plane when `share` of its points lie within in_plane_m of the plate's (upright, min_points or more) plane, and
    touches it within touch_m. xyz (N, 3) metres; returns (plate id, bar id) pairs, the bar absorbed."""
    from scipy.spatial import cKDTree

    hosts = []
    for i in [i for i, inst in imap.instances.items() if inst.label == plate]:
        idx = imap.points_of(i)
        if len(idx) >= min_points:
            c, n = fit_plane(xyz[idx])
            if abs(float(n[2])) < 0.3:
                hosts.append((i, c, n, cKDTree(xyz[idx])))
    out = []
    for i, inst in [(i, inst) for i, inst in imap.instances.items() if inst.label == label]:
        idx = imap.points_of(i)
        if not len(idx):
            continue
        for j, c, n, tree in hosts:
            in_plane = (np.abs((xyz[idx] - c) @ n) <= in_plane_m).mean() >= share
            if in_plane and tree.query(xyz[idx], k=1)[0].min() <= touch_m:
                imap.owner[idx] = j
                imap.instances[j].add_evidence(inst.evidence)
                del imap.instances[i]
                out.append((j, i))
                break
    return out
