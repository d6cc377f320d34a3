"""Off-surface hand-over on constructed scan points: a luminaire's rim goes from the ceiling to the luminaire, a
luminaire the ceiling swallowed whole becomes a candidate, the ceiling itself stays; a plate no mask covered,
scanned as lines far apart, is one free cluster, and so is a plate in strips with the unnamed piece between them;
a panel scanned along its edge is an upright piece; a sparsely scanned luminaire is a sheet under the ceiling; a
"luminaire" in the ceiling's plane and no brighter than it is a patch of it; the parts of a mask off the ceiling
around them are its fixtures; a grille keeps its slotted face and gives the ceiling round it back."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.lifting import Evidence, InstanceMap
from asbuilt.orchestrator.surfaces import (ceiling_sheets, dim_lights, fixtures_off_surfaces, flat_in_walls,
                                           free_clusters, free_with_pieces, off_surface_candidates, off_surface_parts,
                                           plate_groups, plate_rests, plate_strips, reclaim_off_surface,
                                           slotted_patches, trim_to_grilles, upright_pieces)

RNG = np.random.default_rng(5)
CEILING_Z = 2.6
PLANES = np.array([[0.0, 0.0, 1.0, -CEILING_Z], [0.0, 0.0, 1.0, 0.0]])


def _grid(x0, x1, y0, y1, z, step=0.02, noise=0.003):
    """Scan points on a horizontal rectangle at height z (metres)."""
    x, y = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    pts = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], 1)
    return pts + RNG.normal(0, noise, pts.shape)


def _scene():
    """Ceiling 3 x 3 m with two 0.6 m luminaires hanging 44 mm below it: (points, ceiling, light a, light b)."""
    ceiling = _grid(0, 3, 0, 3, CEILING_Z)
    keep = ~(((ceiling[:, 0] > 0.5) & (ceiling[:, 0] < 1.1) & (ceiling[:, 1] > 0.5) & (ceiling[:, 1] < 1.1))
             | ((ceiling[:, 0] > 1.9) & (ceiling[:, 0] < 2.5) & (ceiling[:, 1] > 1.9) & (ceiling[:, 1] < 2.5)))
    ceiling = ceiling[keep]
    light_a = _grid(0.5, 1.1, 0.5, 1.1, CEILING_Z - 0.044)
    light_b = _grid(1.9, 2.5, 1.9, 2.5, CEILING_Z - 0.044)
    pts = np.vstack([ceiling, light_a, light_b])
    n0, n1 = len(ceiling), len(ceiling) + len(light_a)
    return pts, np.arange(n0), np.arange(n0, n1), np.arange(n1, len(pts))


def _map(n, parts):
    imap = InstanceMap(n)
    for k, (idx, label) in enumerate(parts):
        imap.add_observation(idx, Evidence(view=k, mask=0, score=0.8, label=label, probability=0.95, n_points=len(idx)))
    return imap


def test_a_luminaires_rim_goes_from_the_ceiling_to_the_luminaire():
    pts, ceiling, light_a, light_b = _scene()
    centre = light_a[np.abs(pts[light_a, :2] - [0.8, 0.8]).max(axis=1) < 0.24]
    imap = _map(len(pts), [(np.concatenate([ceiling, light_a, light_b]), "ceiling"), (centre, "light")])
    light_id = int(imap.owner[centre[0]])
    gained = reclaim_off_surface(imap, pts, PLANES)
    assert (imap.owner[light_a] == light_id).all()
    assert gained[light_id] == len(light_a) - len(centre)
    assert (imap.owner[ceiling] != light_id).all()
    assert not (imap.owner[light_b] == light_id).any()


def test_a_luminaire_swallowed_by_the_ceiling_is_a_candidate_and_the_ceiling_is_not():
    pts, ceiling, light_a, light_b = _scene()
    imap = _map(len(pts), [(np.arange(len(pts)), "ceiling")])
    found = off_surface_candidates(imap, pts, PLANES)
    assert sorted(len(c) for c in found) == sorted([len(light_a), len(light_b)])
    assert {frozenset(c.tolist()) for c in found} == {frozenset(light_a.tolist()), frozenset(light_b.tolist())}
    flat = _map(len(ceiling), [(np.arange(len(ceiling)), "ceiling")])
    assert off_surface_candidates(flat, pts[ceiling], PLANES) == []
    assert reclaim_off_surface(flat, pts[ceiling], PLANES) == {}


def test_a_sparsely_scanned_luminaire_the_ceiling_took_is_one_sheet_and_the_ceilings_noise_is_none():
    ceiling = _grid(0, 3, 0, 3, CEILING_Z, step=0.05)
    sparse = _grid(0.5, 1.2, 0.5, 1.2, CEILING_Z - 0.044, step=0.07, noise=0.002)
    noise = _grid(2.0, 2.8, 2.0, 2.8, CEILING_Z - 0.022, step=0.06, noise=0.001)
    pts = np.vstack([ceiling, sparse, noise])
    imap = _map(len(pts), [(np.arange(len(pts)), "ceiling")])
    assert off_surface_candidates(imap, pts, PLANES) == []
    got = ceiling_sheets(imap, pts, PLANES)
    assert len(got) == 1 and set(got[0]) == set(range(len(ceiling), len(ceiling) + len(sparse)))
    wall = _map(len(pts), [(np.arange(len(pts)), "wall")])
    assert ceiling_sheets(wall, pts, PLANES) == []


def test_a_plate_no_mask_covered_is_one_free_cluster_and_free_ceiling_points_and_crumbs_are_none():
    pts, ceiling, light_a, light_b = _scene()
    lines = [np.c_[np.full(40, x), np.linspace(1.0, 2.0, 40), np.full(40, 1.2)] for x in np.arange(0.2, 0.8, 0.09)]
    plate = np.vstack(lines) + RNG.normal(0, 0.003, (40 * len(lines), 3))
    crumbs = RNG.normal(0, 0.01, (20, 3)) + [2.0, 0.5, 1.0]
    pts = np.vstack([pts, plate, crumbs])
    n_plate = len(plate)
    imap = _map(len(pts), [(light_a, "light"), (light_b, "light")])
    got = free_clusters(imap, pts, PLANES)
    start = len(pts) - n_plate - len(crumbs)
    assert len(got) == 1 and set(got[0]) == set(range(start, start + n_plate))



def test_a_patch_of_the_ceiling_named_light_goes_back_to_it_and_a_luminaire_proud_of_it_or_brighter_stays():
    pts, ceiling, light_a, light_b = _scene()
    flush = pts.copy()
    flush[light_a, 2] = CEILING_Z + RNG.normal(0, 0.003, len(light_a))
    rgb = np.full((len(pts), 3), 235, np.uint8)
    rgb[light_a] = 228
    rgb[light_b] = 228
    imap = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light"), (light_b, "light")])
    ceiling_id, a_id, b_id = (int(imap.owner[i[0]]) for i in (ceiling, light_a, light_b))
    assert dim_lights(imap, flush, rgb) == {a_id: ceiling_id}, "in the ceiling's plane and darker: the ceiling"
    assert (imap.owner[light_a] == ceiling_id).all() and a_id not in imap.instances
    assert (imap.owner[light_b] == b_id).all(), "a dark luminaire hanging 44 mm below the ceiling stays one"
    rgb[light_a] = 235
    again = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light")])
    assert dim_lights(again, flush, rgb) == {a_id: ceiling_id}, "in its plane and as bright: a patch of it"
    sagging = flush.copy()
    sagging[light_a, 2] -= 0.015
    again = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light")])
    assert dim_lights(again, sagging, rgb) == {a_id: ceiling_id}, "1.5 cm under the ceiling around, as bright"
    rgb[light_a] = 252
    lit = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light")])
    assert dim_lights(lit, flush, rgb) == {}, "a lit diffuser flush with the ceiling is a luminaire"
    rgb[light_a] = 228
    rgb[light_a[::4]] = 250
    framed = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light")])
    assert dim_lights(framed, flush, rgb) == {}, "a dark frame round a bright diffuser is a luminaire"


def test_a_patch_a_little_brighter_than_a_shaded_ceiling_goes_back_to_it_and_a_lit_diffuser_stays():
    pts, ceiling, light_a, _ = _scene()
    flush = pts.copy()
    flush[light_a, 2] = CEILING_Z + RNG.normal(0, 0.003, len(light_a))
    rgb = np.full((len(pts), 3), 220, np.uint8)
    shade = np.clip(RNG.normal(220, 15, len(ceiling)), 0, 255).astype(np.uint8)
    rgb[ceiling] = shade[:, None]
    rgb[light_a] = np.clip(RNG.normal(223, 15, len(light_a)), 0, 255).astype(np.uint8)[:, None]
    imap = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light")])
    ceiling_id, a_id = int(imap.owner[ceiling[0]]), int(imap.owner[light_a[0]])
    assert dim_lights(imap, flush, rgb) == {a_id: ceiling_id}, "3 levels over a ceiling shaded ±15: a patch of it"
    rgb[light_a] = np.clip(RNG.normal(240, 8, len(light_a)), 0, 255).astype(np.uint8)[:, None]
    lit = _map(len(pts), [(ceiling, "ceiling"), (light_a, "light")])
    assert dim_lights(lit, flush, rgb) == {}, "20 levels over the shaded ceiling: a lit diffuser flush with it"


def _upright(x0, x1, z0, z1, y, step=0.03, noise=0.003):
    """Scan points on an upright rectangle in the plane y (metres), x in [x0, x1), z in [z0, z1)."""
    x, z = np.meshgrid(np.arange(x0, x1, step), np.arange(z0, z1, step))
    pts = np.stack([x.ravel(), np.full(x.size, y), z.ravel()], 1)
    return pts + RNG.normal(0, noise, pts.shape)


def test_a_screen_seen_in_strips_is_its_free_strips_with_the_unnamed_piece_between_them():
    left, piece, right = (_upright(x, x + 0.3, 0.5, 1.3, 1.5) for x in (0.5, 0.8, 1.1))
    named, beside = _upright(2.0, 2.3, 0.5, 1.3, 1.5), _upright(2.35, 2.6, 0.5, 1.3, 1.5)
    lone_piece, lone_free = _upright(0.5, 0.8, 0.5, 1.3, 0.2), _upright(2.0, 2.3, 0.5, 1.3, 0.2)
    pts = np.vstack([left, piece, right, named, beside, lone_piece, lone_free])
    cut = np.cumsum([0, len(left), len(piece), len(right), len(named), len(beside), len(lone_piece), len(lone_free)])
    part = [np.arange(cut[k], cut[k + 1]) for k in range(7)]
    imap = _map(len(pts), [(part[1], "unknown"), (part[3], "urinal"), (part[5], "unknown")])
    pieces = [int(imap.owner[part[1][0]]), int(imap.owner[part[5][0]])]
    clusters = free_clusters(imap, pts, PLANES, min_points=15)
    got = free_with_pieces(imap, pts, clusters, pieces)
    assert len(got) == 1 and set(got[0]) == set(np.concatenate(part[:3]))
    assert free_with_pieces(imap, pts, clusters, pieces, min_points=len(got[0]) + 1) == []
    assert free_with_pieces(imap, pts, clusters, []) == []


def _scan_line(x0, x1, y, z, n=12, noise=0.002):
    """n scan points along a level line across an upright plate in the plane y, at height z (metres)."""
    pts = np.column_stack([np.linspace(x0, x1, n), np.full(n, y), np.full(n, z)])
    return pts + RNG.normal(0, noise, pts.shape)


def test_scan_lines_of_one_upright_screen_group_but_lines_on_a_pipe_or_in_two_planes_do_not():
    screen = [_scan_line(0.5, 0.95, 1.5, z) for z in (0.6, 0.85, 1.1)]
    crossing = [_scan_line(2.0, 2.45, 1.5, 0.6), _scan_line(2.0, 2.45, 1.8, 0.85)]
    along = [_scan_line(3.0, 3.45, 1.5, 2.3), _scan_line(3.5, 3.95, 1.5, 2.3)]
    pts = np.vstack(screen + crossing + along)
    imap = InstanceMap(len(pts))
    got = plate_strips(imap, pts, PLANES)
    assert len(got) == 1 and sorted(got[0]) == list(range(36)), "one screen: its three lines; a line is no plate"
    assert plate_strips(imap, pts, PLANES, min_points=37) == []
    imap.add_observation(np.arange(12, 24), Evidence(view=0, mask=0, score=0.8, label="partition", probability=0.95,
                                                     n_points=12))
    assert plate_strips(imap, pts, PLANES) == [], "a line a mask holds is no free line"


def test_the_free_rest_of_a_partitions_plate_goes_with_it_but_a_parallel_plate_or_a_line_does_not():
    side, rest, behind, far = (_upright(x0, x1, 0.3, 1.9, y, step=0.04, noise=0.002)
                               for x0, x1, y in ((0.5, 1.0, 1.5), (1.02, 1.22, 1.5), (0.6, 0.8, 1.54), (1.5, 1.7, 1.5)))
    edge = _scan_line(0.45, 0.45, 1.5, 0.3, n=20) + np.column_stack([np.zeros(20), np.zeros(20), np.linspace(0, 1.5, 20)])
    pts = np.vstack([side, rest, behind, far, edge])
    cut = np.cumsum([len(side), len(rest), len(behind), len(far)])
    imap = _map(len(pts), [(np.arange(cut[0]), "partition")])
    host = int(imap.owner[0])
    got = plate_rests(imap, pts, PLANES, [host])
    assert [(h, sorted(c)) for h, c in got] == [(host, list(range(cut[0], cut[1])))], "only the rest in its plane"
    assert plate_rests(imap, pts, PLANES, []) == []
    assert plate_rests(imap, pts, PLANES, [host], touch_m=0.03) == [], "a gap wider than touch_m parts them"


def test_a_door_lying_flat_in_the_wall_face_goes_back_to_the_wall_and_one_set_in_or_framed_stays():
    walls = np.array([[0.0, 1.0, 0.0, 0.0]])
    face = _upright(0.0, 4.0, 0.0, 2.6, 0.0)
    for leaf_y, framed, back in ((0.0, False, True), (-0.05, False, False), (0.0, True, False)):
        opening = (face[:, 0] > 1.0) & (face[:, 0] < 1.9) & (face[:, 2] < 2.1)
        leaf = _upright(1.0, 1.9, 0.0, 2.1, leaf_y)
        frame = (np.vstack([_upright(0.95, 1.0, 0.0, 2.15, 0.025), _upright(1.9, 1.95, 0.0, 2.15, 0.025),
                            _upright(0.95, 1.95, 2.1, 2.15, 0.025)]) if framed else np.zeros((0, 3)))
        pts = np.vstack([face[~opening], leaf, frame])
        n_face = int((~opening).sum())
        imap = _map(len(pts), [(np.arange(n_face), "wall"), (np.arange(n_face, len(pts)), "door")])
        got = flat_in_walls(imap, pts, walls)
        assert bool(got) == back, (leaf_y, framed)
        assert (len(set(imap.owner.tolist())) == 1) == back


def test_a_partition_lying_in_the_wall_face_goes_back_to_it_and_a_panel_against_the_wall_or_across_it_stays():
    walls = np.array([[0.0, 1.0, 0.0, 0.0]])
    face = _upright(0.0, 4.0, 0.0, 2.6, 0.0)
    strip = (face[:, 0] > 1.0) & (face[:, 0] < 1.3) & (face[:, 2] > 0.3) & (face[:, 2] < 1.8)
    against = _upright(2.0, 2.9, 0.2, 1.9, 0.025)
    across = _upright(0.3, 1.8, 0.2, 1.9, 0.0)[:, [1, 0, 2]] + [3.5, 0.0, 0.0]
    pts = np.vstack([face[~strip], face[strip], against, across])
    cut = np.cumsum([int((~strip).sum()), int(strip.sum()), len(against), len(across)])
    spans = [(np.arange(cut[0]), "wall"), (np.arange(cut[0], cut[1]), "partition"),
             (np.arange(cut[1], cut[2]), "partition"), (np.arange(cut[2], cut[3]), "partition")]
    imap = _map(len(pts), spans)
    wall, strip_id, against_id, across_id = (int(imap.owner[i]) for i in (0, cut[0], cut[1], cut[2]))
    assert flat_in_walls(_map(len(pts), spans), pts, walls, labels=("door",)) == {}, "only the labels asked"
    assert flat_in_walls(imap, pts, walls) == {strip_id: wall}, "only the strip of the wall's own face"
    assert imap.instances[against_id].label == "partition" and imap.instances[across_id].label == "partition"



def test_the_wall_a_urinals_mask_spilled_onto_goes_back_and_a_patch_of_wall_named_urinal_is_dropped():
    walls = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    face = _upright(0.0, 3.0, 0.0, 2.6, 0.0)
    spill = (face[:, 0] > 0.9) & (face[:, 0] < 1.5) & (face[:, 2] > 0.4) & (face[:, 2] < 1.2)
    patch = (face[:, 0] > 2.0) & (face[:, 0] < 2.5) & (face[:, 2] > 0.4) & (face[:, 2] < 1.0)
    bowl = _upright(1.0, 1.4, 0.5, 1.1, 0.12)
    rest = face[~spill & ~patch]
    pts = np.vstack([rest, face[spill], bowl, face[patch]])
    cut = np.cumsum([len(rest), int(spill.sum()), len(bowl), int(patch.sum())])
    spans = [(np.arange(cut[0]), "wall"), (np.arange(cut[0], cut[2]), "urinal"), (np.arange(cut[2], cut[3]), "urinal")]
    imap = _map(len(pts), spans)
    wall, urinal, patch_id = (int(imap.owner[i]) for i in (0, cut[0], cut[2]))
    got = fixtures_off_surfaces(imap, pts, walls)
    assert got == {urinal: int(spill.sum()), patch_id: int(patch.sum())}
    assert (imap.owner[cut[0]:cut[1]] == wall).all() and (imap.owner[cut[1]:cut[2]] == urinal).all()
    assert patch_id not in imap.instances and (imap.owner[cut[2]:] == wall).all()
    assert fixtures_off_surfaces(imap, pts, walls) == {}, "nothing more on the surface"


def test_a_grille_flush_with_the_ceiling_is_found_by_its_dark_slots_but_a_dark_strip_or_a_door_leaf_is_not():
    ceiling = _grid(0, 3, 0, 3, CEILING_Z)
    rgb = np.full((len(ceiling), 3), 235, np.uint8)
    x, y = ceiling[:, 0], ceiling[:, 1]
    grille = (x > 1.0) & (x < 1.4) & (y > 1.0) & (y < 1.4)
    slots = grille & (np.floor((x - 1.0) / 0.04) % 2 == 1)
    strip = (x > 0.2) & (x < 2.6) & (y > 2.5) & (y < 2.54)
    rgb[slots | strip] = 25
    imap = InstanceMap(len(ceiling))
    imap.add_observation(np.arange(len(ceiling)), Evidence(0, 0, 0.9, "ceiling", 0.95, len(ceiling)))
    (patch,) = slotted_patches(imap, ceiling, rgb)
    assert np.isin(np.nonzero(grille)[0], patch).mean() > 0.9 and len(patch) < 1.3 * grille.sum()
    assert slotted_patches(imap, ceiling, np.full_like(rgb, 235)) == []
    leaf = np.zeros(len(ceiling), bool)
    leaf[(x > 1.0) & (x < 1.9) & (y > 0.1) & (y < 2.2)] = True
    dark = rgb.copy()
    dark[leaf] = 25
    dark[grille] = 235
    assert slotted_patches(imap, ceiling, dark) == [], "a dark leaf 2 m long is no grille"


def test_a_grille_in_a_sparsely_scanned_wall_is_found_but_the_dark_edge_of_a_door_beside_the_wall_is_not():
    xs, zs = np.arange(0.0, 4.0, 0.08), np.arange(0.0, 2.6, 0.08)
    wall = np.array([[x, RNG.normal(0, 0.003), z] for x in xs for z in zs])
    x, z = wall[:, 0], wall[:, 2]
    rgb = np.full((len(wall), 3), 200, np.uint8)
    grille = (x > 1.0) & (x < 1.45) & (z > 2.0) & (z < 2.3)
    rgb[grille & ((np.round(x / 0.08) + np.round(z / 0.08)) % 2 == 1)] = 25    # slots 11 cm apart, diagonally
    edge = (x > 3.0) & (x < 3.3) & (z > 0.9) & (z < 1.2)
    rgb[edge] = 25
    leaf = np.array([[3.3 + dx, -0.03, dz] for dx in np.arange(0.0, 0.9, 0.05) for dz in np.arange(0.0, 2.0, 0.05)])
    pts = np.vstack([wall, leaf])
    rgb = np.vstack([rgb, np.full((len(leaf), 3), 120, np.uint8)])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(wall)), Evidence(0, 0, 0.9, "wall", 0.95, len(wall)))
    found = slotted_patches(imap, pts, rgb)
    assert len(found) == 2, "the grille and, with no door beside it, the dark patch"
    imap.add_observation(np.arange(len(wall), len(pts)), Evidence(0, 1, 0.9, "door", 0.95, len(leaf)))
    (patch,) = slotted_patches(imap, pts, rgb)
    assert np.isin(np.nonzero(grille)[0], patch).mean() > 0.9 and not np.isin(np.nonzero(edge)[0], patch).any(), \
        "the door's dark edge the wall held is no grille"


def test_the_ceiling_a_grilles_mask_spilled_onto_goes_back_but_its_frame_and_a_grille_alone_stay():
    pts = _grid(0, 3, 0, 3, CEILING_Z)
    x, y = pts[:, 0], pts[:, 1]
    grille = (x > 1.0) & (x < 1.4) & (y > 1.0) & (y < 1.4)
    slots = grille & (x > 1.025) & (x < 1.375) & (y > 1.025) & (y < 1.375) & (np.floor((y - 1.0) / 0.04) % 2 == 1)
    pts[grille & ~slots, 2] -= 0.022
    rgb = np.full((len(pts), 3), 230, np.uint8)
    rgb[slots] = 25
    spill = (x > 0.7) & (x < 1.8) & (y > 0.8) & (y < 1.6)
    imap = _map(len(pts), [(np.nonzero(~spill)[0], "ceiling"), (np.nonzero(spill)[0], "vent")])
    ceiling_id, vent_id = int(imap.owner[0]), int(imap.owner[np.argmax(grille)])
    got = trim_to_grilles(imap, pts, rgb, PLANES)
    assert list(got) == [vent_id]
    kept = imap.owner == vent_id
    assert kept[grille].mean() > 0.95 and kept[spill & ~grille].mean() < 0.1
    assert (imap.owner[spill & ~kept] == ceiling_id).all()
    imap = _map(len(pts), [(np.nonzero(~grille)[0], "ceiling"), (np.nonzero(grille)[0], "vent")])
    assert trim_to_grilles(imap, pts, rgb, PLANES) == {}, "a grille seen alone keeps its points"


def test_the_parts_of_a_mask_off_the_ceiling_around_them_are_its_separate_fixtures_and_crumbs_are_none():
    pts, ceiling, a, b = _scene()
    crumb = np.array([[1.5, 0.3, CEILING_Z - 0.05], [1.52, 0.3, CEILING_Z - 0.05]])
    pts = np.vstack([pts, crumb])
    parts = off_surface_parts(pts, PLANES)
    assert sorted(set(p.tolist()) for p in parts) == sorted([set(a.tolist()), set(b.tolist())])
    assert off_surface_parts(pts[a], PLANES) == [], "nothing of it on a plane: no part stands off a surface"


def test_lines_close_side_by_side_make_one_plate_only_when_together_they_are_wide():
    lines = [np.column_stack([np.full(25, 1.0), np.full(25, 1.0 + 0.08 * k), np.linspace(0.45, 1.3, 25)])
             + RNG.normal(0, 0.004, (25, 3)) for k in range(4)]
    pts = np.vstack(lines)
    parts = [np.arange(25 * k, 25 * (k + 1)) for k in range(4)]
    (group,) = plate_groups(pts, parts, min_spread_m=0.02, group_spread_m=0.05)
    assert len(group) == 100
    assert plate_groups(pts, parts[:2], min_spread_m=0.02, group_spread_m=0.05) == [], "two lines 8 cm apart: a bar"
    assert plate_groups(pts, parts[:2]) == [], "two lines 8 cm apart spread 4 cm, under the 5 cm a pair needs alone"


def test_a_panel_scanned_along_its_edge_is_an_upright_piece_and_a_level_strip_or_a_short_stub_is_not():
    rng = np.random.default_rng(17)
    pts, ceiling, light_a, light_b = _scene()
    z = np.arange(0.2, 2.0, 0.045)
    edge = np.c_[np.full(len(z), 1.5), np.full(len(z), 1.5), z] + rng.normal(0, 0.003, (len(z), 3))
    level = np.c_[np.linspace(0.3, 1.3, 30), np.full(30, 2.6), np.full(30, 1.0)] + rng.normal(0, 0.003, (30, 3))
    stub = np.c_[np.full(20, 2.5), np.full(20, 0.4), np.linspace(1.0, 1.2, 20)] + rng.normal(0, 0.003, (20, 3))
    big = np.vstack([np.c_[np.full(40, x), np.full(40, 0.3), np.linspace(0.5, 1.3, 40)] for x in (2.0, 2.05)])
    start = len(pts)
    pts = np.vstack([pts, edge, level, stub, big])
    imap = _map(len(pts), [(light_a, "light"), (light_b, "light")])
    got = upright_pieces(imap, pts, PLANES)
    assert len(got) == 1 and set(got[0]) == set(range(start, start + len(edge)))
    imap.add_observation(got[0], Evidence(view=9, mask=0, score=0.8, label="partition", probability=0.95,
                                          n_points=len(edge)))
    assert upright_pieces(imap, pts, PLANES) == [], "an owned edge is no free piece"
    beside = _map(len(pts), [(light_a, "light"), (np.arange(start + 1, start + 4), "partition")])
    assert upright_pieces(beside, pts, PLANES) == [], "a strip beside an object is a piece of it"


def test_a_luminaire_hanging_below_the_ceiling_stays_one_though_the_ceiling_took_the_luminaire_round_it():
    ceiling = _grid(0, 3, 0, 3, CEILING_Z)
    ceiling = ceiling[~((ceiling[:, 0] > 1.6) & (ceiling[:, 0] < 2.8) & (ceiling[:, 1] > 1.6) & (ceiling[:, 1] < 2.8))]
    panel = _grid(1.6, 2.8, 1.6, 2.8, CEILING_Z - 0.044)
    inner = (panel[:, 0] > 1.9) & (panel[:, 0] < 2.5) & (panel[:, 1] > 1.9) & (panel[:, 1] < 2.5)
    pts = np.vstack([ceiling, panel[~inner], panel[inner]])
    n_light = int(inner.sum())
    rgb = np.full((len(pts), 3), 230, np.uint8)
    spans = [(np.arange(len(pts) - n_light), "ceiling"), (np.arange(len(pts) - n_light, len(pts)), "light")]
    light = int(_map(len(pts), spans).owner[-1])
    assert light in dim_lights(_map(len(pts), spans), pts, rgb), "the band round it hangs at its level"
    assert dim_lights(_map(len(pts), spans), pts, rgb, ceiling_z=CEILING_Z) == {}, "44 mm under the ceiling"
