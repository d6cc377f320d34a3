"""Walls, floor and ceiling give up the scan points that stand off their plane: to the object beside them (a
luminaire's frame, a grille's rim), or as candidate objects of their own to be labelled (a luminaire the ceiling
masks swallowed whole); clusters of points no instance owns are candidates too."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .recut import linked_groups, plane_distance

SURFACES = ("wall", "floor", "ceiling")


@dataclass(frozen=True)
class SurfaceSettings:
    """Thresholds of the off-surface hand-over (metres unless said)."""

    off_m: float = 0.02
    """A point farther than this from every wall, floor and ceiling plane is not part of the surface."""
    reach_m: float = 0.05
    """Off-surface points this close to an object's points join that object, hop by hop."""
    hops: int = 3
    link_m: float = 0.05
    """Off-surface points left over and linked closer than this form one candidate object."""
    min_points: int = 30
    sheet_link_m: float = 0.1
    """Off-ceiling points linked closer than this form one level sheet (a luminaire the scan saw sparsely)."""
    sheet_off_m: float = 0.03
    """A sheet whose points lie this far off the ceiling's plane at the median is a candidate (the tail of the
    range noise of the ceiling itself lies at 2-2.5 cm, a luminaire's diffuser at 3.5-5 cm)."""


def _off_surface(imap, xyz: np.ndarray, planes: np.ndarray, s: SurfaceSettings) -> np.ndarray:
    """Indices of the points owned by surface instances that lie beyond s.off_m of every site plane (P, 4)."""
    surface_ids = [i for i, inst in imap.instances.items() if inst.label in SURFACES]
    owned = np.nonzero(np.isin(imap.owner, surface_ids))[0]
    return owned[plane_distance(xyz[owned], np.asarray(planes, float).reshape(-1, 4)) > s.off_m]


def reclaim_off_surface(imap, xyz: np.ndarray, planes: np.ndarray,
                        s: SurfaceSettings = SurfaceSettings()) -> dict[int, int]:
    """Hand the off-plane points of surface instances to the nearest object instance within s.reach_m, growing
    s.hops times so that a rim reaches its fixture; xyz (N, 3) metres, planes (P, 4). Returns {instance: points
    gained}."""
    from scipy.spatial import cKDTree

    cand = _off_surface(imap, xyz, planes, s)
    objects = [i for i, inst in imap.instances.items() if inst.label not in SURFACES]
    targets = np.nonzero(np.isin(imap.owner, objects))[0]
    gained: dict[int, int] = {}
    for _ in range(s.hops):
        if not len(cand) or not len(targets):
            break
        dist, near = cKDTree(xyz[targets]).query(xyz[cand], k=1)
        take = dist <= s.reach_m
        if not take.any():
            break
        new_owner = imap.owner[targets[near[take]]]
        imap.owner[cand[take]] = new_owner
        imap.strength[cand[take]] = imap.strength[targets[near[take]]]
        for i, c in zip(*np.unique(new_owner, return_counts=True)):
            gained[int(i)] = gained.get(int(i), 0) + int(c)
        targets = np.concatenate([targets, cand[take]])
        cand = cand[~take]
    return gained


def off_surface_candidates(imap, xyz: np.ndarray, planes: np.ndarray,
                           s: SurfaceSettings = SurfaceSettings()) -> list[np.ndarray]:
    """Clusters (index arrays of at least s.min_points, points linked closer than s.link_m) of the off-plane points
    that surface instances still own; xyz (N, 3) metres, planes (P, 4)."""
    return linked_groups(xyz, _off_surface(imap, xyz, planes, s), s.link_m, s.min_points)


def ceiling_sheets(imap, xyz: np.ndarray, planes: np.ndarray,
                   s: SurfaceSettings = SurfaceSettings()) -> list[np.ndarray]:
    """Level sheets hanging under the ceiling that its masks took: clusters (index arrays of at least s.min_points,
    linked closer than s.sheet_link_m) of the off-plane points ceiling instances own, lying s.sheet_off_m or more
    off the site planes (P, 4) at the median. xyz (N, 3) metres."""
    ceilings = [i for i, inst in imap.instances.items() if inst.label == "ceiling"]
    cand = _off_surface(imap, xyz, planes, s)
    cand = cand[np.isin(imap.owner[cand], ceilings)]
    planes = np.asarray(planes, float).reshape(-1, 4)
    return [idx for idx in linked_groups(xyz, cand, s.sheet_link_m, s.min_points)
            if float(np.median(plane_distance(xyz[idx], planes))) >= s.sheet_off_m]


def off_plane_crop(points: np.ndarray, planes: np.ndarray, *, off_m: float = 0.02, min_off: int = 15,
                   max_share: float = 0.7, margin_m: float = 0.03) -> np.ndarray | None:
    """(N,) bool: the points of a fixture that leaked over its mounting surface which lie within the box of its
    points off every site plane (P, 4) (more than off_m off, at least min_off of them, at most max_share of all)
    grown by margin_m: the grille with the slots between its bars, without the ceiling around it. None when the
    (N, 3) metre points hold no such part."""
    off = plane_distance(points, np.asarray(planes, float).reshape(-1, 4)) > off_m
    if off.sum() < min_off or off.mean() > max_share:
        return None
    lo, hi = points[off].min(axis=0) - margin_m, points[off].max(axis=0) + margin_m
    inside = ((points >= lo) & (points <= hi)).all(axis=1)
    return inside if not inside.all() else None


def off_surface_parts(points: np.ndarray, planes: np.ndarray, *, off_m: float = 0.02, link_m: float = 0.06,
                      min_points: int = 15) -> list[np.ndarray]:
    """The connected parts (index arrays into the (N, 3) metre points, linked closer than link_m, at least
    min_points each) of the points standing more than off_m off every site plane (P, 4), when some points lie on
    a plane: what a mask took besides the wall or ceiling around it. [] when none lie on a plane."""
    off = np.nonzero(plane_distance(points, np.asarray(planes, float).reshape(-1, 4)) > off_m)[0]
    if len(off) == len(points):
        return []
    return linked_groups(points, off, link_m, min_points)


def free_off_plane(imap, xyz: np.ndarray, planes: np.ndarray, off_m: float) -> np.ndarray:
    """Indices of the scan points no instance owns that stand more than off_m off every site plane (P, 4)."""
    free = np.nonzero(imap.owner < 0)[0]
    planes = np.asarray(planes, float).reshape(-1, 4)
    return free[plane_distance(xyz[free], planes) > off_m] if len(planes) else free


FREE_ALONE_MIN = 60
"""Fewest points of a cluster of free scan points tried as an object on its own (a plate no mask covered)."""
FREE_WITH_PIECES_MIN = 15
"""Fewest points of a cluster of free scan points tried with the doubtful pieces it touches."""


def free_clusters(imap, xyz: np.ndarray, planes: np.ndarray, *, off_m: float = 0.02, link_m: float = 0.12,
                  min_points: int = FREE_ALONE_MIN) -> list[np.ndarray]:
    """Clusters (index arrays of at least min_points) of the scan points no instance owns, standing more than off_m
    off every site plane (P, 4), linked closer than link_m (a plate seen at a grazing angle scans as lines far
    apart): objects no mask covered, such as a cubicle side seen edge-on. xyz (N, 3) metres."""
    return linked_groups(xyz, free_off_plane(imap, xyz, planes, off_m), link_m, min_points)


class _Groups:
    """Union-find over items 0..n-1: which group each item has been joined into."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def root(self, k: int) -> int:
        """The item standing for k's group."""
        while self.parent[k] != k:
            self.parent[k] = self.parent[self.parent[k]]
            k = self.parent[k]
        return k

    def join(self, a: int, b: int) -> None:
        """Put a's group into b's."""
        self.parent[self.root(a)] = self.root(b)


def upright_plate(points: np.ndarray, *, rms_m: float = 0.01, upright_nz: float = 0.2,
                  min_spread_m: float = 0.05) -> np.ndarray | None:
    """The (3,) unit normal of the plane the (N, 3) metre points fit within rms_m (RMS) when it lies within
    upright_nz of level and they spread at least min_spread_m (RMS) across their longest line (a plate standing
    upright, not a line); None otherwise."""
    q = points - points.mean(axis=0)
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    n = np.sqrt(len(points))
    return vt[2] if sv[2] / n <= rms_m and abs(float(vt[2, 2])) < upright_nz and sv[1] / n >= min_spread_m else None


def upright_pieces(imap, xyz: np.ndarray, planes: np.ndarray, *, min_points: int = FREE_WITH_PIECES_MIN,
                   max_points: int = FREE_ALONE_MIN, min_height_m: float = 0.4, rms_m: float = 0.015,
                   upright_nz: float = 0.2, clear_m: float = 0.06) -> list[np.ndarray]:
    """Free clusters (`free_clusters`) of min_points up to max_points (larger ones are tried alone anyway) that
    stand upright: at least min_height_m tall and lying within rms_m (RMS) of a plane whose normal is within
    upright_nz of level, a bar seen edge-on included, and clear_m clear of every instance but the surfaces (a
    cubicle panel or a screen scanned along its edge, too few points for a cluster tried alone; a strip beside an
    object is a piece of it). xyz (N, 3) metres; planes (P, 4) the site planes; index arrays."""
    from scipy.spatial import cKDTree

    objects = np.nonzero(np.isin(imap.owner, [i for i, inst in imap.instances.items()
                                              if inst.label not in SURFACES]))[0]
    tree = cKDTree(xyz[objects]) if len(objects) else None
    out = []
    for c in free_clusters(imap, xyz, planes, min_points=min_points):
        if len(c) >= max_points:
            continue
        pts = xyz[c]
        if float(np.ptp(pts[:, 2])) < min_height_m or upright_plate(pts, rms_m=rms_m, upright_nz=upright_nz,
                                                                    min_spread_m=0.0) is None:
            continue
        if tree is None or not np.isfinite(tree.query(pts, k=1, distance_upper_bound=clear_m)[0]).any():
            out.append(c)
    return out


def plate_strips(imap, xyz: np.ndarray, planes: np.ndarray, *, min_cluster: int = 4, min_points: int = 15,
                 gap_m: float = 0.35) -> list[np.ndarray]:
    """Free clusters (`free_clusters` of at least min_cluster points) grouped where they lie in one upright plate
    (`plate_groups`): the scan lines of a urinal screen seen apart. xyz (N, 3) metres; planes (P, 4) the site
    planes; index arrays."""
    return plate_groups(xyz, free_clusters(imap, xyz, planes, min_points=min_cluster), min_points=min_points,
                        gap_m=gap_m)


def plate_groups(xyz: np.ndarray, parts: list[np.ndarray], *, min_points: int = 15, gap_m: float = 0.35,
                 rms_m: float = 0.01, upright_nz: float = 0.2, min_spread_m: float = 0.05,
                 group_spread_m: float | None = None, min_members: int = 2) -> list[np.ndarray]:
    """Point sets (index arrays into xyz (N, 3) metres) grouped where they lie in one upright plate: two within
    gap_m of each other whose points together fit a plane within rms_m (RMS) with a normal within upright_nz of
    level and spread at least min_spread_m (RMS) across their line (`upright_plate`). Groups of min_members sets
    or more and at least min_points points in all, whose points all together spread group_spread_m across their
    line when that is given (lines close side by side pair up, the plate they make must be wide)."""
    from scipy.spatial import cKDTree

    if len(parts) < 2:
        return []
    which = np.concatenate([np.full(len(c), k) for k, c in enumerate(parts)])
    every = np.concatenate(parts)
    tree = cKDTree(xyz[every])
    sets = _Groups(len(parts))
    for k, c in enumerate(parts):
        near = {int(which[j]) for hits in tree.query_ball_point(xyz[c], gap_m) for j in hits}
        for other in sorted(near - {k}):
            if other > k and sets.root(other) != sets.root(k) and upright_plate(
                    xyz[np.concatenate([c, parts[other]])], rms_m=rms_m, upright_nz=upright_nz,
                    min_spread_m=min_spread_m) is not None:
                sets.join(other, k)
    groups: dict[int, list[int]] = {}
    for k in range(len(parts)):
        groups.setdefault(sets.root(k), []).append(k)
    out = []
    for members in groups.values():
        idx = np.concatenate([parts[k] for k in members])
        if len(members) >= min_members and len(idx) >= min_points and (group_spread_m is None or upright_plate(
                xyz[idx], rms_m=rms_m, upright_nz=upright_nz, min_spread_m=group_spread_m) is not None):
            out.append(idx)
    return out


def plate_rests(imap, xyz: np.ndarray, planes: np.ndarray, hosts: list[int], *, min_points: int = 12,
                touch_m: float = 0.06, reach_m: float = 0.3, coplanar_m: float = 0.02) -> list[tuple[int, np.ndarray]]:
    """Free clusters (`free_clusters` of at least min_points) that are one upright plate (`upright_plate`) and
    continue the plate of one of the `hosts` (instance ids): its points come within touch_m of the cluster and
    those of them within reach_m lie within coplanar_m of the cluster's plane at the median (the rest of a cubicle
    side or a screen that its mask cut short). (host, cluster index array) pairs, the nearest host for each
    cluster; xyz (N, 3) metres, planes (P, 4) the site planes."""
    from scipy.spatial import cKDTree

    held = np.nonzero(np.isin(imap.owner, list(hosts)))[0] if hosts else np.zeros(0, int)
    if not len(held):
        return []
    tree = cKDTree(xyz[held])
    out = []
    for c in free_clusters(imap, xyz, planes, min_points=min_points):
        touched = held[sorted({j for hits in tree.query_ball_point(xyz[c], touch_m) for j in hits})]
        normal = upright_plate(xyz[c]) if len(touched) else None
        if normal is None:
            continue
        centre = xyz[c].mean(axis=0)
        near = held[sorted({j for hits in tree.query_ball_point(xyz[c], reach_m) for j in hits})]
        own = cKDTree(xyz[c])
        best, best_d = None, touch_m
        for h in np.unique(imap.owner[touched]).tolist():
            d = float(own.query(xyz[touched[imap.owner[touched] == h]], k=1)[0].min())
            mine = near[imap.owner[near] == h]
            if d <= best_d and float(np.median(np.abs((xyz[mine] - centre) @ normal))) <= coplanar_m:
                best, best_d = h, d
        if best is not None:
            out.append((best, c))
    return out


def free_with_pieces(imap, xyz: np.ndarray, clusters: list[np.ndarray], pieces: list[int], *, touch_m: float = 0.05,
                     min_points: int = 60) -> list[np.ndarray]:
    """Clusters of free scan points (`free_clusters`, index arrays) joined with the instances among `pieces` (ids of
    doubtful pieces) whose points lie within touch_m of them, and with the other clusters those instances touch:
    a urinal screen seen in strips, part free and part a piece a mask cut out of it. Only groups holding at least
    one piece and min_points points in all are returned (free clusters alone are tried as they are). xyz (N, 3)
    metres; index arrays, a piece's points whole."""
    from scipy.spatial import cKDTree

    held = np.nonzero(np.isin(imap.owner, list(pieces)))[0] if pieces else np.zeros(0, int)
    if not clusters or not len(held):
        return []
    tree = cKDTree(xyz[held])
    sets = _Groups(len(clusters))
    by_piece: dict[int, int] = {}
    for k, c in enumerate(clusters):
        near = {int(imap.owner[held[j]]) for hits in tree.query_ball_point(xyz[c], touch_m) for j in hits}
        for piece in near:
            if piece in by_piece:
                sets.join(k, by_piece[piece])
            else:
                by_piece[piece] = k
    groups: dict[int, list[np.ndarray]] = {}
    for piece, k in by_piece.items():
        groups.setdefault(sets.root(k), []).append(imap.points_of(piece))
    out = []
    for r, parts in groups.items():
        idx = np.concatenate([*parts, *(c for k, c in enumerate(clusters) if sets.root(k) == r)])
        if len(idx) >= min_points:
            out.append(idx)
    return out


def dim_lights(imap, xyz: np.ndarray, rgb: np.ndarray, *, ring_m: tuple[float, float] = (0.05, 0.3),
               level_m: float = 0.05, min_ring: int = 20, darker: float = 0.5 / 255, shading: float = 0.25,
               in_plane_m: float = 0.02, ceiling_z: float | None = None, proud_m: float = 0.025) -> dict[int, int]:
    """Luminaires lying in the ceiling's plane and no brighter than the ceiling around them are patches of it: a
    light instance whose median height lies within proud_m of the site's ceiling height ceiling_z (m, when given:
    the band may hold another luminaire the ceiling took) and within in_plane_m of that of the ceiling-owned points
    in the band ring_m outside its plan outline and within level_m of its height (at least min_ring of them; a luminaire
    stands proud of the ceiling or is recessed into it, 3-5 cm, while a patch of the ceiling named a light was seen
    up to 1.5 cm under the ceiling points around it), whose median brightness (max of R, G, B in 0..1) is no
    more above the band's than the larger of `darker` and `shading` times the band's standard deviation (the
    ceiling's own shading, 13-20 levels of 255 on a scan: a patch of it is seen 1-3 levels brighter than the band
    around) and whose brightest tenth is no more above the band's either (a lit diffuser flush with the ceiling
    stays a luminaire), gives its points to the ceiling instance holding most of that band. xyz (N, 3) metres,
    rgb (N, 3) uint8; returns {light: ceiling}."""
    ceilings = [i for i, inst in imap.instances.items() if inst.label == "ceiling"]
    on_ceiling = np.nonzero(np.isin(imap.owner, ceilings))[0]
    lights = [i for i, inst in imap.instances.items() if inst.label == "light"]
    if not len(on_ceiling) or not lights:
        return {}
    value = np.asarray(rgb, float).max(axis=1) / 255.0
    q = xyz[on_ceiling]
    out: dict[int, int] = {}
    for i in lights:
        idx = imap.points_of(i)
        if not len(idx):
            continue
        lo, hi = xyz[idx, :2].min(axis=0), xyz[idx, :2].max(axis=0)
        out_by = np.maximum(np.maximum(lo - q[:, :2], q[:, :2] - hi), 0.0).max(axis=1)
        z = float(np.median(xyz[idx, 2]))
        if ceiling_z is not None and abs(ceiling_z - z) > proud_m:
            continue
        band = on_ceiling[(out_by > ring_m[0]) & (out_by < ring_m[1]) & (np.abs(q[:, 2] - z) < level_m)]
        if len(band) < min_ring or abs(float(np.median(xyz[band, 2])) - z) > in_plane_m:
            continue
        margin = max(darker, shading * float(value[band].std()))
        if float(np.median(value[idx])) > float(np.median(value[band])) + margin:
            continue
        if float(np.percentile(value[idx], 90)) > float(np.percentile(value[band], 90)) + margin:
            continue
        out[i] = _hand_back(imap, i, idx, band)
    return out


def slotted_patches(imap, xyz: np.ndarray, rgb: np.ndarray, *, labels: tuple[str, ...] = ("wall", "ceiling"),
                    link_m: float = 0.12, min_dark: int = 5, size_m: tuple[float, float] = (0.1, 1.2),
                    grow_m: float = 0.02, door_m: float = 0.05) -> list[np.ndarray]:
    """Grilles a wall or ceiling mask swallowed: connected parts (link_m: a wall far from the scanner leaves 6-10 cm
    between its points) of at least min_dark dark scan points (mean RGB under `features.DARK`: the slots between a
    grille's bars) that a wall or ceiling instance holds, whose two larger extents lie within size_m (a grille,
    square or oblong, not a door leaf nor a dark strip), each with the points that instance holds in the part's
    bounding box grown by grow_m (its bars); none within door_m of a door's point (the dark edge of a door that the
    wall held). xyz (N, 3) metres, rgb (N, 3) uint8; index arrays into xyz."""
    from asbuilt.core.features import DARK

    lum = np.asarray(rgb, float).mean(axis=1) / 255.0
    _, doors = surface_index(imap, xyz, labels=("door",))
    out = []
    for i in [i for i, inst in imap.instances.items() if inst.label in labels]:
        idx = imap.points_of(i)
        for m in linked_groups(xyz, idx[lum[idx] < DARK], link_m, min_dark):
            lo, hi = xyz[m].min(axis=0), xyz[m].max(axis=0)
            ext = np.sort(hi - lo)
            if not (size_m[0] <= ext[1] and ext[2] <= size_m[1]):
                continue
            patch = idx[np.all((xyz[idx] >= lo - grow_m) & (xyz[idx] <= hi + grow_m), axis=1)]
            if doors is None or not np.isfinite(doors.query(xyz[patch], distance_upper_bound=door_m)[0]).any():
                out.append(patch)
    return out


def surface_index(imap, xyz: np.ndarray, labels: tuple[str, ...] = SURFACES) -> tuple[np.ndarray, object]:
    """(held, tree): the scan points that instances labelled one of `labels` hold (index array) and a KD-tree over
    them (None when there are none), for `to_nearest_surface`. xyz (N, 3) metres."""
    from scipy.spatial import cKDTree

    held = np.nonzero(np.isin(imap.owner, [i for i, inst in imap.instances.items() if inst.label in labels]))[0]
    return held, cKDTree(xyz[held]) if len(held) else None


def to_nearest_surface(imap, xyz: np.ndarray, idx: np.ndarray, index: tuple[np.ndarray, object], *,
                       reach_m: float = 0.1, patch: bool = False) -> None:
    """Give the scan points idx to the instance owning the nearest point of `index` (`surface_index`) within
    reach_m of each, or to nobody; with patch (one patch of a surface, wider than reach_m), those beyond reach_m go
    to the instance that takes most of the others. xyz (N, 3) metres."""
    held, tree = index
    owner = np.full(len(idx), -1)
    if tree is not None and len(idx):
        d, j = tree.query(xyz[idx], k=1)
        owner[d <= reach_m] = imap.owner[held[j[d <= reach_m]]]
    if patch and (owner >= 0).any():
        owner[owner < 0] = np.bincount(owner[owner >= 0]).argmax()
    imap.owner[idx] = owner


def trim_to_grilles(imap, xyz: np.ndarray, rgb: np.ndarray, planes: np.ndarray, *, label: str = "vent",
                    grow_m: float = 0.05, relief_m: float = 0.025, min_dark: int = 10, min_back: int = 20,
                    reach_m: float = 0.1) -> dict[int, int]:
    """A grille is its slotted face: the points of a `label` instance lying within relief_m of the wall or ceiling
    plane (P, 4) it sits on, outside the outline of its dark points (mean RGB under `features.DARK`, at least
    min_dark: the slots behind the bars; 1st-99th percentile across that plane, grown by grow_m for the frame
    round them) go back to the surface beside them (`to_nearest_surface`, a patch), when there are min_back of them
    (the ceiling or wall its mask spilled onto). xyz (N, 3) metres, rgb (N, 3) uint8; returns {instance id: points
    given back}."""
    from asbuilt.core.features import DARK

    planes = np.asarray(planes, float).reshape(-1, 4)
    lum = np.asarray(rgb, float).mean(axis=1) / 255.0
    index = surface_index(imap, xyz)
    out: dict[int, int] = {}
    for i in [i for i, inst in imap.instances.items() if inst.label == label]:
        idx = imap.points_of(i)
        dark = lum[idx] < DARK
        if dark.sum() < min_dark or not len(planes):
            continue
        p = xyz[idx]
        dist = np.abs(p @ planes[:, :3].T + planes[:, 3])
        n = planes[int(np.argmin(np.median(dist, axis=0))), :3]
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(float(n[0])) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        uv = np.stack([p @ a, p @ np.cross(n, a)], axis=1)
        lo = np.percentile(uv[dark], 1.0, axis=0) - grow_m
        hi = np.percentile(uv[dark], 99.0, axis=0) + grow_m
        back = idx[~((uv >= lo) & (uv <= hi)).all(axis=1) & (dist.min(axis=1) <= relief_m)]
        if len(back) < min_back:
            continue
        to_nearest_surface(imap, xyz, back, index, reach_m=reach_m, patch=True)
        out[i] = int(len(back))
    return out


def fixtures_off_surfaces(imap, xyz: np.ndarray, planes: np.ndarray, *, labels: tuple[str, ...] = ("urinal", "basin"),
                          face_m: float = 0.015, min_keep: int = 15, reach_m: float = 0.1) -> dict[int, int]:
    """A wall-hung fixture (`labels`) stands off the wall it hangs on: its points within face_m of a site plane
    (P, 4) are the wall or floor its mask spilled onto and go back to the surface beside them
    (`to_nearest_surface`, a patch); an instance left with fewer than min_keep points was a patch of the surface
    and is dropped (the rest of its points to nobody). xyz (N, 3) metres; returns {instance: points given back}."""
    planes = np.asarray(planes, float).reshape(-1, 4)
    index = surface_index(imap, xyz)
    out: dict[int, int] = {}
    for i in [i for i, inst in imap.instances.items() if inst.label in labels]:
        idx = imap.points_of(i)
        if not len(idx) or not len(planes):
            continue
        on = plane_distance(xyz[idx], planes) <= face_m
        if not on.any():
            continue
        to_nearest_surface(imap, xyz, idx[on], index, reach_m=reach_m, patch=True)
        out[i] = int(on.sum())
        if len(idx) - out[i] < min_keep:
            imap.owner[idx[~on]] = -1
            del imap.instances[i]
    return out


def _hand_back(imap, inst_id: int, idx: np.ndarray, around: np.ndarray) -> int:
    """Give instance inst_id's points idx to the instance owning most of the points `around` and drop it; returns
    that host's id."""
    host = int(np.bincount(imap.owner[around]).argmax())
    imap.owner[idx] = host
    del imap.instances[inst_id]
    return host


def flat_in_walls(imap, xyz: np.ndarray, walls: np.ndarray, *, labels: tuple[str, ...] = ("door", "partition"),
                  face_m: float = 0.01, relief_m: float = 0.02, relief_share: float = 0.01, min_relief: int = 10,
                  ring_m: float = 0.3) -> dict[int, int]:
    """Doors and partitions (`labels`) lying flat in a wall's face are patches of that wall: an instance whose
    points' median distance from the nearest of the (W, 4) wall planes is within face_m and that has fewer than
    max(min_relief, relief_share of its points) more than relief_m off it (no leaf set back in its frame or
    standing proud of it, no frame standing out around it; a panel against a wall shows its face 2 cm or more off
    the wall's) gives its points to the wall instance holding most of the wall's face points within ring_m of its
    box. xyz (N, 3) metres; returns {instance: wall}."""
    walls = np.asarray(walls, float).reshape(-1, 4)
    faces = [i for i, inst in imap.instances.items() if inst.label == "wall"]
    held = [i for i, inst in imap.instances.items() if inst.label in labels]
    if not len(walls) or not faces or not held:
        return {}
    on_wall = np.nonzero(np.isin(imap.owner, faces))[0]
    out: dict[int, int] = {}
    for i in held:
        idx = imap.points_of(i)
        if not len(idx):
            continue
        dist = np.abs(xyz[idx] @ walls[:, :3].T + walls[:, 3])
        k = int(np.argmin(np.median(dist, axis=0)))
        relief = int((dist[:, k] > relief_m).sum())
        if float(np.median(dist[:, k])) > face_m or relief >= max(min_relief, relief_share * len(idx)):
            continue
        lo, hi = xyz[idx].min(axis=0) - ring_m, xyz[idx].max(axis=0) + ring_m
        q = xyz[on_wall]
        near = on_wall[((q >= lo) & (q <= hi)).all(axis=1) & (np.abs(q @ walls[k, :3] + walls[k, 3]) <= face_m)]
        if len(near):
            out[i] = _hand_back(imap, i, idx, near)
    return out
