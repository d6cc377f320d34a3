"""Re-cut instances by their scan geometry: the shared helpers (plane distance, handing points to new pieces,
connected parts) and the fixture re-cuts; pipes are in `pipes`, partitions in `plates`."""

from __future__ import annotations

import numpy as np

from .lifting import Evidence, Instance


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


def grow_fixtures(imap, xyz: np.ndarray, planes: np.ndarray, *,
                  labels: tuple[str, ...] = ("basin", "urinal", "light", "vent"),
                  link_m: float = 0.04, surface_m: float = 0.02, small: int = 60,
                  sizes: dict[str, float] | None = None,
                  claim: tuple[str, ...] = ("basin", "urinal")) -> list[dict]:
    """Grow compact fixtures (basins, urinals, luminaires, vents) over the scan points beside them that nothing
    else explains: points off the site's planes (P, 4) that belong to no instance or to a small (under `small`
    points) unknown, pipe or same-label one (a bowl's rim, a frame, the pieces other views saw), linked to the
    fixture within link_m and inside
    the sphere of the fixture's largest size (`COMPACT_SIZES_M`) about its centre. A fixture of a `claim` label
    also takes the points of a larger unknown inside that sphere that lie nearer to it than to every other fixture
    of those labels (as they stood before any grew), linked or not, when the whole still fits one fixture
    (`fits_one`): one mask over the front rims of a row of basins, named nothing. Emptied pieces are dropped. xyz
    (N, 3) metres; returns {"instance", "points"} per grown fixture."""
    from scipy.spatial import cKDTree

    from .lifting import COMPACT_SIZES_M, fits_one

    sizes = sizes or COMPACT_SIZES_M
    planes = np.asarray(planes, float).reshape(-1, 4)
    counts = np.bincount(imap.owner[imap.owner >= 0], minlength=imap.next_id + 1)
    out = []
    fixtures = sorted((i for i, inst in imap.instances.items() if inst.label in labels),
                      key=lambda i: -int(counts[i]) if i < len(counts) else 0)
    large = [i for i, inst in imap.instances.items() if inst.label == "unknown" and counts[i] >= small]
    shared_all = np.nonzero(np.isin(imap.owner, large))[0]
    claimants = np.nonzero(np.isin(imap.owner, [f for f in fixtures if imap.instances[f].label in claim]))[0]
    nearest = (imap.owner[claimants[cKDTree(xyz[claimants]).query(xyz[shared_all], k=1)[1]]]
               if len(shared_all) and len(claimants) else np.zeros(0, int))
    for f in fixtures:
        if f not in imap.instances:
            continue
        label = imap.instances[f].label
        sizes_now = np.bincount(imap.owner[imap.owner >= 0], minlength=imap.next_id + 1)
        loose = [i for i, inst in imap.instances.items()
                 if i != f and inst.label in ("unknown", "pipe", label) and 0 < sizes_now[i] < small]
        pool = np.nonzero((imap.owner < 0) | np.isin(imap.owner, loose))[0]
        idx = imap.points_of(f)
        shared = shared_all[(nearest == f) & np.isin(imap.owner[shared_all], large)] if label in claim else pool[:0]
        pool = np.concatenate([pool, shared])
        if not len(pool) or not len(idx):
            continue
        centre = np.median(xyz[idx], axis=0)
        pool = pool[np.isfinite(xyz[pool]).all(axis=1)]
        pool = pool[(np.linalg.norm(xyz[pool] - centre, axis=1) <= 0.5 * sizes.get(label, 1.0))]
        if len(planes):
            pool = pool[plane_distance(xyz[pool], planes) > surface_m]
        if not len(pool):
            continue
        taken = reached(xyz[pool], xyz[idx], link_m)
        claimed = np.isin(pool, shared) & ~taken
        if claimed.any() and fits_one(np.vstack([xyz[idx], xyz[pool[taken | claimed]]]), sizes.get(label, 1.0)):
            taken |= claimed
        if not taken.any():
            continue
        got = pool[taken]
        donors = set(int(o) for o in imap.owner[got] if o >= 0)
        imap.owner[got] = f
        for d in donors:
            if not (imap.owner == d).any():
                imap.instances[f].add_evidence(e for e in imap.instances[d].evidence if e.label == label)
                del imap.instances[d]
        out.append({"instance": f, "points": int(len(got))})
    return out


COMPACT_HOSTS = ("door", "window", "vent", "light", "urinal", "basin")
"""Fixtures a piece nobody named may be part of (a partition's pieces are re-cut and joined as plates instead)."""


def touching_pieces(imap, xyz: np.ndarray, weak: set[int], *, labels: tuple[str, ...] = COMPACT_HOSTS,
                    touch_m: float = 0.08, min_points: int = 15) -> list[tuple[int, int]]:
    """Pairs (piece, host) of instances that touch: a piece is one of the `weak` instances (unknown, or named too
    weakly to report), its host a fixture of `labels` outside `weak`, with a scan point within touch_m of the
    piece's (about one and a half scan spacings: a urinal's bowl and the lip a mask took apart meet across a line
    of points no mask took). Both hold min_points at least; largest unions first. xyz (N, 3) metres."""
    from scipy.spatial import cKDTree

    counts = np.bincount(imap.owner[imap.owner >= 0], minlength=imap.next_id + 1)
    pieces = sorted(i for i in weak if i in imap.instances and counts[i] >= min_points)
    hosts = [o for o, inst in imap.instances.items()
             if o not in weak and inst.label in labels and counts[o] >= min_points]
    if not pieces or not hosts:
        return []
    held = np.nonzero(np.isin(imap.owner, hosts))[0]
    tree = cKDTree(xyz[held])
    pairs = []
    for i in pieces:
        near = np.unique(np.concatenate(tree.query_ball_point(xyz[imap.points_of(i)], touch_m)).astype(int))
        for o in np.unique(imap.owner[held[near]]).tolist():
            pairs.append((i, o, int(counts[i] + counts[o])))
    return [(i, o) for i, o, _ in sorted(pairs, key=lambda t: -t[2])]


def split_off_fixtures(imap, inst_id: int, xyz: np.ndarray, planes: np.ndarray, *, surface_m: float = 0.02,
                       link_m: float = 0.08, min_points: int = 30) -> list[dict]:
    """Cut an instance that holds several fixtures apart (a row of basins and the wall between them, seen as one
    mask) into its parts: the points off the site's planes (P, 4) beyond surface_m, split where they lie farther
    than link_m apart; at least two parts of min_points are needed. The points on the planes go to the nearest
    other instance close by, or to nobody. xyz (N, 3) metres; returns the records of `recut_instances`, [] when
    the instance is one piece."""
    idx = imap.points_of(inst_id)
    parts = [p for p in off_plane_parts(xyz[idx], planes, surface_m, link_m) if len(p) >= min_points]
    if len(parts) < 2:
        return []
    return recut_instances(imap, [inst_id], idx, parts, xyz, attach_m=surface_m)


def off_plane_parts(points: np.ndarray, planes: np.ndarray, surface_m: float, link_m: float) -> list[np.ndarray]:
    """Positions in (M, 3) metre points of their connected parts (linked closer than link_m) beyond surface_m of
    every plane (P, 4), largest first."""
    off = np.nonzero(plane_distance(points, np.asarray(planes, float).reshape(-1, 4)) > surface_m)[0]
    if not len(off):
        return []
    comp = connected_parts(points[off], link_m)
    ids, counts = np.unique(comp, return_counts=True)
    return [off[comp == k] for k in ids[np.argsort(-counts, kind="stable")]]


def off_plane_core(imap, inst_id: int, xyz: np.ndarray, planes: np.ndarray, *, surface_m: float = 0.02,
                   link_m: float = 0.08, min_points: int = 30, max_share: float = 0.95) -> np.ndarray | None:
    """The largest connected part (points linked closer than link_m) of an instance's points beyond surface_m of
    every site plane (P, 4), when it has at least min_points and at most max_share of the instance (a basin or a
    pipe a mask joined to the wall behind it); None otherwise. xyz (N, 3) metres; an index array."""
    idx = imap.points_of(inst_id)
    parts = off_plane_parts(xyz[idx], planes, surface_m, link_m)
    if not parts:
        return None
    core = idx[parts[0]]
    return core if min_points <= len(core) <= max_share * len(idx) else None


def split_fixture_rows(imap, xyz: np.ndarray, planes: np.ndarray, *, labels: tuple[str, ...] = ("basin", "urinal"),
                       sizes: dict[str, float] | None = None) -> list[int]:
    """Cut every instance of `labels` too large for one fixture (`lifting.fits_one` with its `COMPACT_SIZES_M`
    size: a mask over a row of basins and the wall between) into the fixtures it holds (`split_off_fixtures`);
    each part keeps the instance's evidence and can then join the pieces of its own fixture that other views saw
    (`merge_compact_fragments`). xyz (N, 3) metres, planes (P, 4); returns the ids of the parts."""
    from .lifting import COMPACT_SIZES_M, fits_one

    sizes = sizes or COMPACT_SIZES_M
    made: list[int] = []
    for inst_id in [i for i, inst in imap.instances.items() if inst.label in labels]:
        idx = imap.points_of(inst_id)
        if len(idx) and not fits_one(xyz[idx], sizes[imap.instances[inst_id].label]):
            made.extend(r["instance"] for r in split_off_fixtures(imap, inst_id, xyz, planes))
    return made


def reached(pool: np.ndarray, seeds: np.ndarray, link_m: float) -> np.ndarray:
    """(M,) bool: which of the (M, 3) pool points the (K, 3) seed points reach hop by hop, each hop at most
    link_m (metres)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(pool)
    taken = np.zeros(len(pool), bool)
    frontier = seeds
    while len(frontier):
        hits = np.unique(np.concatenate([np.asarray(h, int) for h in tree.query_ball_point(frontier, link_m)]
                                        + [np.zeros(0, int)]))
        hits = hits[~taken[hits]]
        taken[hits] = True
        frontier = pool[hits]
    return taken


def linked_groups(xyz: np.ndarray, idx: np.ndarray, link_m: float, min_points: int = 1) -> list[np.ndarray]:
    """The connected parts (`connected_parts`, linked closer than link_m) of the points idx (index array into xyz
    (N, 3) metres) that hold min_points at least, as index arrays into xyz."""
    if len(idx) < min_points:
        return []
    comp = connected_parts(xyz[idx], link_m)
    ids, counts = np.unique(comp, return_counts=True)
    return [idx[comp == k] for k, c in zip(ids, counts) if c >= min_points]


def plumb_parts(p: np.ndarray, across_m: float, plumb_m: float) -> np.ndarray:
    """Connected-component id (N,) of (N, 3) metre points linked within across_m across and within plumb_m one
    above the other (`connected_parts` on heights scaled by their ratio): the scan lines of a plumb column."""
    return connected_parts(p * np.array([1.0, 1.0, across_m / plumb_m]), across_m)


def connected_parts(p: np.ndarray, link_m: float) -> np.ndarray:
    """Connected-component id (N,) of (N, 3) points linked when closer than link_m."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(link_m, output_type="ndarray")
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(p), len(p)))
    return connected_components(g, directed=False)[1]
