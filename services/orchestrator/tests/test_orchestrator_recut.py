"""Re-cut of pipe and partition instances on constructed scan points: straight runs cut at tees, single plates."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.orchestrator.lifting import Evidence, InstanceMap, merge_coplanar_fragments
from asbuilt.orchestrator.pipes import (RunSettings, absorb_pipe_pieces, branch_stubs, cut_at_branches, drop_ends,
                                       free_drops, free_pieces_on_pipes, grow_along_axes, hanging_bars, hidden_runs,
                                       join_strips, plumb_columns, resegment_pipes, split_off_runs, straight_runs,
                                       stripes_to_surfaces, stub_heads, surface_points_back, touching_pipes)
from asbuilt.orchestrator.plates import resegment_plates, seam_between, two_faces
from asbuilt.orchestrator.recut import grow_fixtures, off_plane_core, split_fixture_rows, split_off_fixtures

RNG = np.random.default_rng(3)


def _pipe(a, b, r=0.025, step=0.02, noise=0.004, lines=5, rng=None):
    """Scan points on the camera-facing half of a cylinder from a to b (metres), on `lines` scan lines."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = (b - a) / np.linalg.norm(b - a)
    u = np.cross(d, [0, 0, 1] if abs(d[2]) < 0.9 else [1, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    t = np.arange(0, np.linalg.norm(b - a), step)
    ang = np.linspace(-np.pi / 2, np.pi / 2, lines)
    tt, aa = np.meshgrid(t, ang)
    pts = a + tt.reshape(-1, 1) * d + r * (np.cos(aa).reshape(-1, 1) * u + np.sin(aa).reshape(-1, 1) * v)
    return pts + (RNG if rng is None else rng).normal(0, noise, pts.shape)


def _imap(parts, labels, cut):
    """An InstanceMap over the concatenated parts whose instances are cut at the wrong places: instance k owns
    the points whose running index falls in the k-th slice of `cut`."""
    pts = np.vstack(parts)
    imap = InstanceMap(len(pts))
    bounds = np.linspace(0, len(pts), cut + 1).astype(int)
    for k in range(cut):
        idx = np.arange(bounds[k], bounds[k + 1])
        imap.add_observation(idx, Evidence(view=k, mask=0, score=0.8, label=labels, probability=0.9, n_points=len(idx)))
    return pts, imap


def _truth(parts):
    return np.repeat(np.arange(len(parts)), [len(p) for p in parts])


def _matched(imap, truth):
    """How many true parts have an instance with point IoU ≥ 0.8."""
    found = 0
    for t in np.unique(truth):
        T = truth == t
        best = max(((imap.owner == i) & T).sum() / ((imap.owner == i) | T).sum() for i in imap.instances)
        found += best >= 0.8
    return found


def test_a_bend_and_a_tee_are_recut_into_joint_to_joint_runs():
    parts = [_pipe([0, 0, 2.5], [1.0, 0, 2.5]), _pipe([1.0, 0, 2.5], [2.0, 0, 2.5]),
             _pipe([1.0, 0.04, 2.5], [1.0, 1.5, 2.5]), _pipe([2.0, 0, 2.5], [2.0, 0, 1.6])]
    pts, imap = _imap(parts, "pipe", cut=2)
    runs = resegment_pipes(imap, pts)
    assert len(runs) == 4 and len(imap.instances) == 4
    assert _matched(imap, _truth(parts)) == 4
    assert all(len(imap.instances[r["instance"]].evidence) >= 1 for r in runs), "runs keep the evidence they came from"
    assert (imap.owner >= 0).all(), "no point is lost"


def test_a_riser_passing_beside_a_main_is_no_tee_on_it_but_a_drop_from_it_and_a_branch_above_it_are():
    from asbuilt.orchestrator.lifting import split_pipes_at_junctions

    rng = np.random.default_rng(21)
    main = _pipe([0, 0.2, 2.5], [4.0, 0.2, 2.5], r=0.024, rng=rng)
    riser = _pipe([2.0, 0.06, 0.4], [2.0, 0.06, 2.48], r=0.018, rng=rng)    # its top hidden behind the main
    parts = [main, riser]
    pts, imap = _imap(parts, "pipe", cut=2)
    resegment_pipes(imap, pts)
    assert _matched(imap, _truth(parts)) == 2, "the riser's top 14 cm beside the main does not cut it"
    assert split_pipes_at_junctions(imap, pts) == []
    drop = _pipe([1.0, 0.2, 2.47], [1.0, 0.2, 2.1], r=0.015, rng=rng)
    branch = _pipe([3.0, 0.35, 2.66], [3.0, 1.8, 2.66], r=0.015, rng=rng)    # 16 cm above, its riser unseen
    parts = [main, riser, drop, branch]
    pts, imap = _imap(parts, "pipe", cut=3)
    resegment_pipes(imap, pts)
    merge_coplanar_fragments(imap, pts, labels=("pipe",))
    on_main = [pts[imap.points_of(i)] for i in imap.instances]
    on_main = [p for p in on_main if np.ptp(p[:, 0]) > 0.3 and np.ptp(p[:, 1]) < 0.1 and np.ptp(p[:, 2]) < 0.1]
    ends = sorted(round(float(e), 1) for p in on_main for e in (p[:, 0].min(), p[:, 0].max()))
    assert ends == [0.0, 1.0, 1.0, 3.0, 3.0, 4.0], "the main is cut at the drop and below the branch, not at the riser"


def test_a_drop_too_short_to_be_a_run_is_cut_off_its_branch_and_a_stub_above_is_not():
    rng = np.random.default_rng(5)
    branch = _pipe([0, 0, 2.5], [2.0, 0, 2.5], r=0.02, rng=rng)
    drop = _pipe([1.0, 0, 2.47], [1.0, 0, 2.35], r=0.016, step=0.025, lines=3, rng=rng)
    hanger = _pipe([0.5, 0, 2.53], [0.5, 0, 2.6], r=0.005, step=0.025, lines=2, rng=rng)
    pts = np.vstack([branch, drop, hanger])
    truth = np.repeat([0, 1, 2], [len(branch), len(drop), len(hanger)])
    assert not any(set(r) >= set(np.nonzero(truth == 1)[0][3:]) for r in straight_runs(pts)), \
        "the drop's lower part alone is shorter than a run"
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(view=0, mask=0, score=0.8, label="pipe", probability=0.9,
                                                       n_points=len(pts)))
    resegment_pipes(imap, pts)
    drop_owner = np.bincount(imap.owner[truth == 1]).argmax()
    T = truth == 1
    assert ((imap.owner == drop_owner) & T).sum() / ((imap.owner == drop_owner) | T).sum() >= 0.6
    assert len({int(o) for o in imap.owner[truth == 0]}) == 2, "the branch is cut where the drop leaves it"
    assert set(imap.owner[truth == 2].tolist()) <= set(imap.owner[truth == 0].tolist()), "the stub above stays with its pipe"
    level = [np.nonzero(truth == 0)[0]]
    assert hanging_bars(pts, level, RunSettings()) and not hanging_bars(pts[truth != 1], level, RunSettings())


def test_free_points_hanging_below_a_level_run_are_its_drop_but_its_head_and_a_bracket_beside_it_are_not():
    rng = np.random.default_rng(6)
    branch = _pipe([0, 0, 2.5], [2.0, 0, 2.5], r=0.02, rng=rng)
    drop = _pipe([1.0, 0, 2.47], [1.0, 0, 2.37], r=0.016, step=0.025, lines=3, rng=rng)
    bracket = _pipe([0.5, 0.04, 2.5], [0.5, 0.2, 2.5], r=0.008, step=0.02, lines=3, rng=rng)
    head = _pipe([1.0, 0, 2.35], [1.0, 0, 2.3], r=0.02, step=0.015, lines=3, noise=0.002, rng=rng)
    pts = np.vstack([branch, drop, bracket, head])
    truth = np.repeat([0, 1, 2, 3], [len(branch), len(drop), len(bracket), len(head)])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.nonzero(truth == 0)[0], Evidence(view=0, mask=0, score=0.8, label="pipe", probability=0.9,
                                                             n_points=len(branch)))
    made = free_drops(imap, pts, np.zeros((0, 4)))
    assert len(made) == 1 and made[0]["from"] == 0
    assert (imap.owner[truth == 1] == made[0]["instance"]).all() and imap.instances[made[0]["instance"]].label == "pipe"
    assert (imap.owner[truth == 2] < 0).all(), "a level bar beside the run is no drop"
    assert (imap.owner[truth == 3] < 0).all(), "the head at the drop's foot is left for a view to name"


def test_only_pipe_instances_are_recut():
    parts = [_pipe([0, 0, 2.5], [1.0, 0, 2.5]), _pipe([1.0, 0, 2.5], [1.0, 0, 1.5])]
    pts, imap = _imap(parts, "partition", cut=3)
    assert resegment_pipes(imap, pts) == [] and len(imap.instances) == 3


def test_straight_runs_are_contiguous_and_thin():
    a, b = _pipe([0, 0, 0], [1.0, 0, 0]), _pipe([1.5, 0, 0], [2.5, 0, 0])
    runs = straight_runs(np.vstack([a, b]))
    assert len(runs) == 2, "a gap along the axis ends a run"
    assert {len(r) for r in runs} == {len(a), len(b)}


def test_a_stripe_on_a_wall_is_not_a_pipe_and_goes_back_to_the_wall():
    pipe = _pipe([0, 0.1, 2.0], [1.5, 0.1, 2.0])
    stripe = np.column_stack([np.linspace(0, 1.5, 60), RNG.normal(0, 0.004, 60), np.full(60, 1.0)])
    wall = np.array([[x, 0.0, z] for x in np.arange(0, 1.5, 0.05) for z in np.arange(1.1, 1.6, 0.05)])
    pts = np.vstack([pipe, stripe, wall])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pipe) + len(stripe)), Evidence(0, 0, 0.8, "pipe", 0.9, 0))
    imap.add_observation(np.arange(len(pipe) + len(stripe), len(pts)), Evidence(0, 1, 0.9, "wall", 0.9, 0))
    runs = resegment_pipes(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]))
    assert len(runs) == 1 and runs[0]["points"] == len(pipe)
    wall_id = imap.owner[-1]
    assert (imap.owner[len(pipe):len(pipe) + len(stripe)] == wall_id).mean() > 0.9


def _plate(origin, u, v, step=0.04, noise=0.004):
    """Scan points on a flat rectangle origin + a·u + b·v, a, b in [0, 1)."""
    a, b = np.meshgrid(np.arange(0, 1, step / np.linalg.norm(u)), np.arange(0, 1, step / np.linalg.norm(v)))
    pts = np.asarray(origin, float) + a.reshape(-1, 1) * np.asarray(u, float) + b.reshape(-1, 1) * np.asarray(v, float)
    return pts + RNG.normal(0, noise, pts.shape)


def test_touching_partitions_are_cut_into_single_plates_and_a_single_plate_is_left_alone():
    side = _plate([1.0, 0, 0.1], [0, 1.5, 0], [0, 0, 1.8])
    front_a = _plate([1.0, 1.52, 0.1], [0.85, 0, 0], [0, 0, 1.8])
    front_b = _plate([1.0, 1.52, 0.1], [-0.85, 0, 0], [0, 0, 1.8])
    front_b = front_b[front_b[:, 0] < 0.8]
    parts = [side, front_a, front_b]
    pts, imap = _imap(parts, "partition", cut=1)
    made = resegment_plates(imap, pts)
    assert len(made) == 3 and _matched(imap, _truth(parts)) == 3
    lone, lone_map = _imap([side], "partition", cut=1)
    assert resegment_plates(lone_map, lone) == [] and len(lone_map.instances) == 1


def test_a_row_of_fronts_is_cut_where_the_cubicle_sides_abut_it():
    fronts = [_plate([x, 1.52, 0.1], [0.9, 0, 0], [0, 0, 1.8]) for x in (0.0, 0.9, 1.8)]
    sides = [_plate([x, 0.0, 0.1], [0, 1.5, 0], [0, 0, 1.8]) for x in (0.9, 1.8)]
    row, row_map = _imap([np.vstack(fronts)], "partition", cut=1)
    pts = np.vstack([row] + sides)
    imap = InstanceMap(len(pts))
    imap.instances, imap.owner[: len(row)], imap.next_id = dict(row_map.instances), 0, 1
    start = len(row)
    for k, side in enumerate(sides):
        imap.add_observation(np.arange(start, start + len(side)), Evidence(9, k, 0.8, "partition", 0.9, len(side)))
        start += len(side)
    resegment_plates(imap, pts)
    truth = np.repeat(np.arange(5), [len(f) for f in fronts] + [len(s) for s in sides])
    assert _matched(imap, truth) == 5


def test_coplanar_fronts_are_cut_at_the_joint_where_the_side_behind_shows_and_scan_stripes_are_no_joint():
    step = 0.012
    fronts = [_plate([x0, 1.52, 0.1], [x1 - x0, 0, 0], [0, 0, 1.8], step=step) for x0, x1 in ((0.0, 0.88), (0.92, 1.8))]
    joint = _plate([0.9, 1.545, 0.1], [0.02, 0, 0], [0, 0, 1.8], step=step)
    parts = [fronts[0], fronts[1], joint]
    pts, imap = _imap(parts, "partition", cut=1)
    resegment_plates(imap, pts)
    assert _matched(imap, _truth(parts)[: len(pts)]) >= 2
    assert len({int(imap.owner[i]) for i in range(len(fronts[0]) + len(fronts[1]))} - {-1}) == 2

    def apart(a, b):
        rest = (imap.owner != a) & (imap.owner != b)
        return seam_between(pts[imap.owner == a], pts[imap.owner == b], context=pts[rest])

    merge_coplanar_fragments(imap, pts, apart=apart)
    assert imap.owner[0] != imap.owner[len(fronts[0])]
    merge_coplanar_fragments(imap, pts)
    assert imap.owner[0] == imap.owner[len(fronts[0])]
    striped = _plate([0.0, 1.52, 0.1], [1.8, 0, 0], [0, 0, 1.8], step=step)
    striped = striped[(np.floor(striped[:, 0] / 0.1) % 2 == 0) | (striped[:, 0] > 1.0)]
    plain, plain_map = _imap([striped], "partition", cut=1)
    assert resegment_plates(plain_map, plain) == [] and len(plain_map.instances) == 1


def test_an_unknown_pipe_with_the_wall_behind_it_is_cut_to_the_pipe_and_a_bowl_is_not():
    pipe = _pipe([0, 0.08, 2.0], [1.5, 0.08, 2.0])
    wall = np.array([[x, 0.0, z] for x in np.arange(0, 1.5, 0.03) for z in np.arange(1.85, 2.15, 0.03)])
    pts = np.vstack([pipe, wall])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.8, "unknown", 0.3, len(pts)))
    made = split_off_runs(imap, 0, pts, np.array([[0.0, 1.0, 0.0, 0.0]]))
    assert len(made) == 1 and abs(made[0]["points"] - len(pipe)) <= 3
    assert (imap.owner[len(pipe):] == -1).mean() > 0.9, "the wall patch leaves the run"
    th, ph = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0.2, np.pi / 2, 12))
    bowl = np.column_stack([0.25 * np.sin(ph.ravel()) * np.cos(th.ravel()), 0.3 + 0.25 * np.sin(ph.ravel()) * np.sin(th.ravel()),
                            0.85 - 0.2 * np.cos(ph.ravel())])
    bmap = InstanceMap(len(bowl))
    bmap.add_observation(np.arange(len(bowl)), Evidence(0, 0, 0.8, "unknown", 0.3, len(bowl)))
    assert split_off_runs(bmap, 0, bowl, np.array([[0.0, 1.0, 0.0, 0.0]])) == []



def test_an_unknown_junction_touching_a_run_is_cut_into_its_runs_and_a_bar_frame_away_from_pipes_is_not():
    main = _pipe([0.0, 1.0, 2.4], [1.0, 1.0, 2.4])
    stub = _pipe([1.0, 1.0, 2.4], [1.4, 1.0, 2.4])
    drop = _pipe([1.2, 1.0, 2.37], [1.2, 1.0, 1.95], r=0.015, step=0.015, lines=3)
    frame = np.vstack([_pipe([3.0, 0.0, 1.0], [4.0, 0.0, 1.0], r=0.02), _pipe([3.5, 0.0, 1.02], [3.5, 0.0, 1.9], r=0.02)])
    parts = [main, np.vstack([stub, drop]), frame]
    pts = np.vstack(parts)
    truth = _truth(parts)
    imap = InstanceMap(len(pts))
    ids = [imap.add_observation(np.nonzero(truth == k)[0], Evidence(k, 0, 0.8, lab, 0.9, int((truth == k).sum())))[0]
           for k, lab in enumerate(["pipe", "unknown", "unknown"])]
    planes = np.array([[0.0, 0.0, 1.0, -2.6]])
    assert touching_pipes(imap, pts, ids[1:]) == {ids[1]}
    assert split_off_runs(imap, ids[1], pts, planes) == [], "no surface behind it: not a run plus its wall"
    made = split_off_runs(imap, ids[1], pts, planes, min_surface=0.0)
    assert len(made) == 2
    n_stub, n_drop = len(stub), len(drop)
    owners = imap.owner[len(main):len(main) + n_stub + n_drop]
    a, b = np.bincount(owners[:n_stub]).argmax(), np.bincount(owners[n_stub:]).argmax()
    assert a != b and (owners[:n_stub] == a).mean() > 0.8 and (owners[n_stub:] == b).mean() > 0.9
    assert touching_pipes(imap, pts, [ids[2]]) == set()

WALL_Y0 = np.array([[0.0, 1.0, 0.0, 0.0]])


def _basin_row():
    """A 1.6 x 0.5 m wall patch in the plane y = 0 and two basins 0.9 m apart standing off it: (wall, [basins])."""
    wall = _plate([0.0, 0.0, 0.6], [1.6, 0, 0], [0, 0, 0.5], step=0.02)
    return wall, [RNG.normal(0, 0.05, (150, 3)) * [2.0, 1.0, 0.6] + [x, 0.2, 0.8] for x in (0.35, 1.25)]


def test_an_unknown_holding_two_basins_and_the_wall_between_is_cut_into_the_basins_and_one_basin_is_not():
    wall, basins = _basin_row()
    parts = [wall] + basins
    pts, imap = _imap(parts, "unknown", cut=1)
    planes = WALL_Y0
    made = split_off_fixtures(imap, 0, pts, planes)
    assert len(made) == 2
    truth = _truth(parts)
    for b in (1, 2):
        owners = imap.owner[truth == b]
        assert (owners == np.bincount(owners[owners >= 0]).argmax()).mean() > 0.9
    assert imap.owner[truth == 1][0] != imap.owner[truth == 2][0]
    assert (imap.owner[truth == 0] < 0).mean() > 0.8
    one, one_map = _imap([wall, basins[0]], "unknown", cut=1)
    assert split_off_fixtures(one_map, 0, one, planes) == []


def test_the_free_lower_end_of_a_drop_is_where_its_device_is_and_a_drop_onto_a_fixture_has_none():
    branch = _pipe([0.0, 1.0, 2.3], [2.0, 1.0, 2.3])
    drop = _pipe([1.0, 1.0, 2.27], [1.0, 1.0, 1.95], r=0.015, step=0.01)
    feed = _pipe([1.6, 1.0, 2.27], [1.6, 1.0, 1.2], r=0.015)
    fixture = RNG.normal(0, 0.04, (80, 3)) + [1.6, 1.0, 1.15]
    parts = [branch, drop, feed, fixture]
    pts = np.vstack(parts)
    truth = _truth(parts)
    imap = InstanceMap(len(pts))
    for k, lab in enumerate(["pipe", "pipe", "pipe", "basin"]):
        idx = np.nonzero(truth == k)[0]
        imap.add_observation(idx, Evidence(k, 0, 0.9, lab, 0.95, len(idx)))
    ends = drop_ends(imap, pts, ceiling_z=2.6)
    assert len(ends) == 1
    assert (truth[ends[0]] == 1).all() and pts[ends[0], 2].max() < 1.95 + 0.07 + 0.02


def test_an_unnamed_drop_seen_with_its_head_gives_the_head_as_its_free_lower_end():
    branch = _pipe([0.0, 1.0, 2.5], [2.0, 1.0, 2.5])
    drop = _pipe([1.0, 1.0, 2.47], [1.0, 1.0, 2.38], r=0.012, step=0.03)
    head = RNG.normal(0, 0.015, (25, 3)) + [1.0, 1.0, 2.34]
    parts = [branch, drop, head]
    pts = np.vstack(parts)
    truth = _truth(parts)
    imap = InstanceMap(len(pts))
    imap.add_observation(np.nonzero(truth == 0)[0], Evidence(0, 0, 0.9, "pipe", 0.95, int((truth == 0).sum())))
    unnamed = np.nonzero(truth > 0)[0]
    imap.add_observation(unnamed, Evidence(1, 0, 0.9, "unknown", 0.6, len(unnamed)))
    assert drop_ends(imap, pts, ceiling_z=2.7) == [], "only pipes by default"
    ends = drop_ends(imap, pts, ceiling_z=2.7, labels=("unknown",), max_share=0.9)
    assert len(ends) == 1 and (truth[ends[0]] == 2).mean() > 0.8 and (truth[ends[0]] == 2).sum() >= 20


def _pipe_pieces(parts):
    """(points, InstanceMap with one pipe instance per part, the instance ids in the parts' order)."""
    pts = np.vstack(parts)
    truth = _truth(parts)
    imap = InstanceMap(len(pts))
    for k in range(len(parts)):
        idx = np.nonzero(truth == k)[0]
        imap.add_observation(idx, Evidence(k, 0, 0.9, "pipe", 0.95, len(idx)))
    return pts, imap, [int(imap.owner[np.nonzero(truth == k)[0][0]]) for k in range(len(parts))]


def test_a_collar_proud_of_a_run_joins_it_when_asked_but_a_two_point_stub_as_far_off_does_not():
    run = _pipe([0.0, 0.0, 2.3], [2.0, 0.0, 2.3])
    collar = _pipe([0.9, 0.0, 2.3], [0.98, 0.0, 2.3], r=0.06, noise=0.002)
    stub = np.array([[1.5, 0.06, 2.3], [1.52, 0.06, 2.3]])
    pts, imap, (run_id, collar_id, stub_id) = _pipe_pieces([run, collar, stub])
    assert len(collar) >= 5
    assert absorb_pipe_pieces(imap, pts) == [], "3 cm off the circle at most"
    assert absorb_pipe_pieces(imap, pts, tol_m=0.05, min_points=5) == [(run_id, collar_id)]
    assert stub_id in imap.instances


def test_a_small_piece_on_a_runs_axis_joins_it_and_a_branch_beside_it_does_not():
    run = _pipe([0.0, 0.0, 2.3], [2.0, 0.0, 2.3])
    piece = _pipe([2.05, 0.0, 2.3], [2.13, 0.0, 2.3])
    branch = _pipe([1.0, 0.05, 2.3], [1.0, 0.13, 2.3])
    pts, imap, (run_id, piece_id, branch_id) = _pipe_pieces([run, piece, branch])
    assert len(piece) < 30 and len(branch) < 30
    assert absorb_pipe_pieces(imap, pts) == [(run_id, piece_id)]
    assert branch_id in imap.instances and piece_id not in imap.instances


def test_strips_of_a_wide_pipe_are_one_run_and_two_thin_pipes_side_by_side_are_two():
    for _ in range(5):
        wide = _pipe([0, 0, 2.5], [2.0, 0, 2.5], r=0.065, lines=13)
        strips = straight_runs(wide)
        assert len([r for r in strips if len(r) > 0.1 * len(wide)]) >= 2, "line RANSAC cuts a wide pipe into strips"
        joined = join_strips(wide, strips, RunSettings())
        assert max(len(r) for r in joined) >= 0.9 * len(wide)
    for gap in (0.08, 0.2):
        pair = np.vstack([_pipe([0, 0, 2.5], [2.0, 0, 2.5], r=0.015), _pipe([0, gap, 2.5], [2.0, gap, 2.5], r=0.015)])
        runs = join_strips(pair, straight_runs(pair), RunSettings())
        assert len(runs) == 2 and {len(r) for r in runs} == {len(pair) // 2}


def test_a_run_is_cut_where_a_thin_drop_leaves_it_its_head_is_found_and_a_hanger_is_no_branch():
    run = _pipe([0, 0, 2.5], [3.0, 0, 2.5], r=0.025)
    z = np.linspace(2.44, 2.3, 10)
    drop = np.c_[np.full(10, 1.5), np.full(10, 0.02), z] + RNG.normal(0, 0.003, (10, 3))
    hanger = np.c_[np.full(6, 0.8), np.zeros(6), np.linspace(2.56, 2.7, 6)]
    ceiling = np.c_[RNG.uniform(0, 3, 400), RNG.uniform(-0.5, 0.5, 400), np.full(400, 2.7)]
    pts = np.vstack([run, drop, hanger, ceiling])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(run)), Evidence(0, 0, 0.8, "pipe", 0.9, len(run)))
    planes = np.array([[0.0, 0.0, 1.0, -2.7]])
    stubs = branch_stubs(imap, pts, planes)
    heads = stub_heads(imap, pts, stubs)
    assert len(heads) == 1
    head, drop = heads[0]
    assert pts[head, 2].max() < 2.36 and abs(drop["start"][2] - 2.5) < 0.02 and abs(drop["end"][0] - 1.5) < 0.02
    cuts = cut_at_branches(imap, pts, stubs)
    assert len(cuts) == 1 and abs(cuts[0]["cut_at"][0] - 1.5) < 0.05, cuts
    left, right = imap.owner[: len(run)][run[:, 0] < 1.45], imap.owner[: len(run)][run[:, 0] > 1.55]
    assert len(set(left)) == 1 and len(set(right)) == 1 and left[0] != right[0]
    assert (imap.owner[len(run):] == -1).all(), "the drop's points stay free for their own instance"
    sparse = np.c_[np.full(5, 2.2), np.zeros(5), [2.56, 2.585, 2.61, 2.63, 2.69]]   # last scan line 7 cm below
    bare = np.vstack([run, hanger, sparse, ceiling])
    lone = InstanceMap(len(bare))
    lone.add_observation(np.arange(len(run)), Evidence(0, 0, 0.8, "pipe", 0.9, len(run)))
    assert branch_stubs(lone, bare, planes) == [], "a hanger up to the ceiling is no branch"
    rod = np.c_[np.full(6, 2.2), np.zeros(6), [2.53, 2.555, 2.58, 2.6, 2.615, 2.675]]
    taken = np.vstack([run, rod, ceiling])
    topped = InstanceMap(len(taken))
    topped.add_observation(np.arange(len(run)), Evidence(0, 0, 0.8, "pipe", 0.9, len(run)))
    topped.add_observation(np.r_[len(run) + 5, np.arange(len(run) + 6, len(taken))],
                           Evidence(1, 0, 0.9, "ceiling", 0.95, len(ceiling) + 1))
    assert branch_stubs(topped, taken, planes) == [], "nor is one scanned sparsely whose top the ceiling's mask took"


@pytest.mark.parametrize("label", ["pipe", "valve"])
def test_a_pipe_or_valve_lying_on_the_ceiling_plane_goes_back_to_the_ceiling_and_a_hanging_pipe_stays(label):
    ceiling = np.c_[RNG.uniform(0, 3, 3000), RNG.uniform(0, 3, 3000), 2.7 + RNG.normal(0, 0.003, 3000)]
    stripe = np.c_[RNG.uniform(0.5, 2.5, 200), RNG.uniform(1.0, 1.1, 200), 2.7 + RNG.normal(0, 0.003, 200)]
    hanging = _pipe([0.2, 2.0, 2.55], [2.8, 2.0, 2.55])
    pts = np.vstack([ceiling, stripe, hanging])
    imap = InstanceMap(len(pts))
    for k, (lo, n, lab) in enumerate([(0, 3000, "ceiling"), (3000, 200, label), (3200, len(hanging), "pipe")]):
        imap.add_observation(np.arange(lo, lo + n), Evidence(k, 0, 0.9, lab, 0.95, n))
    planes = np.array([[0.0, 0.0, 1.0, -2.7], [0.0, 0.0, 1.0, 0.0]])
    back = stripes_to_surfaces(imap, pts, planes)
    assert len(back) == 1
    assert (imap.owner[3000:3200] == imap.owner[0]).all()
    assert imap.instances[int(imap.owner[3300])].label == "pipe"


def test_a_riser_masked_with_the_wall_strip_behind_it_keeps_its_bar_and_gives_the_strip_back():
    wall = np.c_[RNG.uniform(0, 3, 3000), RNG.normal(0, 0.003, 3000), RNG.uniform(0, 2.6, 3000)]
    strip = np.c_[RNG.uniform(1.0, 1.2, 900), RNG.normal(0, 0.003, 900), RNG.uniform(0.3, 2.6, 900)]
    riser = _pipe([1.1, 0.06, 0.3], [1.1, 0.06, 2.6], r=0.02)
    riser = riser[riser[:, 1] > 0.055]
    pts = np.vstack([wall, strip, riser])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(3000), Evidence(0, 0, 0.9, "wall", 0.95, 3000))
    imap.add_observation(np.arange(3000, len(pts)), Evidence(1, 0, 0.9, "pipe", 0.95, len(pts) - 3000))
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    assert len(stripes_to_surfaces(imap, pts, planes)) == 1
    assert (imap.owner[3000:3900] == imap.owner[0]).all(), "the strip goes back to the wall"
    kept = imap.owner[3900:]
    assert len(set(kept)) == 1 and imap.instances[int(kept[0])].label == "pipe", "the riser stays a pipe"


def test_a_riser_seen_in_pieces_takes_its_axis_back_from_the_wall_an_unknown_and_nobody_but_not_across_a_gap():
    wall = np.c_[RNG.uniform(0, 3, 3000), RNG.normal(0, 0.003, 3000), RNG.uniform(0, 2.6, 3000)]
    riser = _pipe([1.1, 0.06, 0.3], [1.1, 0.06, 2.0], r=0.02)
    riser = riser[riser[:, 1] > 0.055]
    beyond = _pipe([1.1, 0.06, 2.4], [1.1, 0.06, 2.6], r=0.02)
    beyond = beyond[beyond[:, 1] > 0.055]
    pts = np.vstack([wall, riser, beyond])
    z = pts[:, 2]
    on_riser = np.zeros(len(pts), bool)
    on_riser[3000:3000 + len(riser)] = True
    imap = InstanceMap(len(pts))
    run = on_riser & (z >= 0.9) & (z < 1.5)
    mixed = (on_riser & (z >= 1.5) & (z < 1.8)) | ((np.arange(len(pts)) < 3000) & (np.abs(pts[:, 0] - 1.1) < 0.1)
                                                     & (z >= 1.5) & (z < 1.8))
    walled = (np.arange(len(pts)) < 3000) | (on_riser & (z < 0.6))
    imap.add_observation(np.nonzero(walled & ~mixed)[0], Evidence(0, 0, 0.9, "wall", 0.95, 3000))
    imap.add_observation(np.nonzero(run)[0], Evidence(1, 0, 0.9, "pipe", 0.95, int(run.sum())))
    imap.add_observation(np.nonzero(mixed)[0], Evidence(2, 0, 0.8, "unknown", 0.6, int(mixed.sum())))
    wall_id, run_id = int(imap.owner[0]), int(imap.owner[np.nonzero(run)[0][0]])
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    grown = grow_along_axes(imap, pts, planes)
    assert set(grown) == {run_id}
    assert (imap.owner[on_riser] == run_id).all(), "the whole riser: wall-owned foot, the unknown's share, the rest"
    assert (imap.owner[:3000][np.abs(pts[:3000, 1]) < 0.02] != run_id).all(), "the wall behind stays off the riser"
    assert (imap.owner[3000 + len(riser):] < 0).all(), "a stretch 40 cm beyond the riser's end is not reached"
    assert (imap.owner[mixed & ~on_riser] >= 0).all() and wall_id in imap.instances


def test_a_stripe_named_pipe_on_a_wall_the_site_planes_missed_takes_none_of_that_wall():
    wall = np.c_[RNG.uniform(0, 3, 3000), np.full(3000, 1.5) + RNG.normal(0, 0.003, 3000), RNG.uniform(0, 2.6, 3000)]
    stripe = np.c_[np.linspace(1.0, 1.4, 20), np.full(20, 1.505), np.full(20, 1.2)]
    pts = np.vstack([wall, stripe])
    imap = InstanceMap(len(pts))
    w, _ = imap.add_observation(np.arange(3000), Evidence(0, 0, 0.9, "wall", 0.95, 3000))
    imap.add_observation(np.arange(3000, len(pts)), Evidence(1, 0, 0.9, "pipe", 0.95, 20))
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    grow_along_axes(imap, pts, planes)
    assert (imap.owner[:3000] == w).all()


def test_a_drop_keeps_off_the_free_head_below_it_and_a_supply_off_the_basin_it_rises_into():
    drop = _pipe([1.5, 1.5, 2.5], [1.5, 1.5, 2.1], r=0.015, rng=np.random.default_rng(5))
    head = np.c_[RNG.normal(1.5, 0.012, 30), RNG.normal(1.5, 0.012, 30), RNG.uniform(2.02, 2.08, 30)]
    supply = _pipe([1.0, 0.06, 0.2], [1.0, 0.06, 0.62], r=0.018, rng=np.random.default_rng(6))
    bowl = np.c_[RNG.uniform(0.75, 1.25, 300), RNG.uniform(0.02, 0.45, 300), RNG.uniform(0.68, 0.85, 300)]
    pts = np.vstack([drop, head, supply, bowl])
    n1, n2, n3 = len(drop), len(drop) + len(head), len(drop) + len(head) + len(supply)
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(n1), Evidence(0, 0, 0.9, "pipe", 0.95, n1))
    imap.add_observation(np.arange(n2, n3), Evidence(0, 1, 0.9, "pipe", 0.95, n3 - n2))
    basin, _ = imap.add_observation(np.arange(n3, len(pts)), Evidence(0, 2, 0.8, "unknown", 0.6, len(bowl)))
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, -2.8]])
    grow_along_axes(imap, pts, planes)
    assert (imap.owner[n1:n2] < 0).all(), "the head under the drop is left to be tried as its device"
    assert (imap.owner[n3:] == basin).all(), "the bowl stays whole"


def test_free_points_of_a_drop_under_a_pipe_are_a_piece_but_far_or_wall_points_are_not():
    main = _pipe([0.2, 1.0, 2.55], [2.8, 1.0, 2.55])
    drop = _pipe([1.5, 1.0, 2.52], [1.5, 1.0, 2.38], r=0.015)
    far = _pipe([1.5, 2.0, 1.2], [1.5, 2.0, 1.0], r=0.015)
    on_wall = np.c_[RNG.uniform(0.5, 0.7, 20), RNG.normal(0, 0.002, 20), RNG.uniform(2.4, 2.5, 20)]
    pts = np.vstack([main, drop, far, on_wall])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(main)), Evidence(0, 0, 0.9, "pipe", 0.95, len(main)))
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -2.7]])
    got = free_pieces_on_pipes(imap, pts, planes)
    assert len(got) == 1 and set(got[0]) == set(range(len(main), len(main) + len(drop)))
    imap.add_observation(np.arange(len(main), len(main) + len(drop)), Evidence(1, 0, 0.9, "unknown", 0.6, len(drop)))
    assert free_pieces_on_pipes(imap, pts, planes) == [], "owned points are no free piece"


def test_a_basin_grows_over_its_free_rim_and_pieces_but_not_onto_the_wall_or_a_far_pipe():
    wall = np.c_[np.zeros(2000), RNG.uniform(0, 2, 2000), RNG.uniform(0, 2, 2000)]
    ang = RNG.uniform(0, np.pi, 600)
    bowl = np.c_[0.25 * np.sin(ang), 1.0 + 0.25 * np.cos(ang), 0.8 + RNG.uniform(-0.1, 0.05, 600)]
    far_pipe = _pipe([0.05, 0.0, 0.3], [0.05, 2.0, 0.3])
    pts = np.vstack([wall, bowl, far_pipe])
    imap = InstanceMap(len(pts))
    seen = 2000 + np.nonzero(bowl[:, 1] < 1.0)[0]
    piece = 2000 + np.nonzero(bowl[:, 1] >= 1.1)[0][:40]
    imap.add_observation(np.arange(2000), Evidence(0, 0, 0.9, "wall", 0.95, 2000))
    imap.add_observation(seen, Evidence(0, 1, 0.9, "basin", 0.95, len(seen)))
    imap.add_observation(piece, Evidence(1, 0, 0.8, "unknown", 0.5, len(piece)))
    imap.add_observation(np.arange(2600, len(pts)), Evidence(0, 2, 0.9, "pipe", 0.95, len(far_pipe)))
    grown = grow_fixtures(imap, pts, np.array([[1.0, 0.0, 0.0, 0.0]]))
    assert len(grown) == 1
    basin = int(imap.owner[seen[0]])
    off_wall = bowl[:, 0] > 0.03
    assert (imap.owner[2000:2600][off_wall] == basin).mean() > 0.95, "the whole bowl off the wall is one basin"
    assert (imap.owner[:2000] != basin).all() and (imap.owner[2600:] != basin).all()


def test_fronts_are_cut_at_a_joint_whose_side_end_another_instance_holds_and_points_spread_behind_are_no_joint():
    step = 0.012
    fronts = [_plate([x0, 1.52, 0.1], [x1 - x0, 0, 0], [0, 0, 1.8], step=step) for x0, x1 in ((0.0, 0.885), (0.915, 1.8))]
    joint = _plate([0.89, 1.545, 0.1], [0.02, 0, 0], [0, 0, 1.8], step=step)
    pts = np.vstack(fronts + [joint])
    n_a, n_ab = len(fronts[0]), len(fronts[0]) + len(fronts[1])
    assert not seam_between(pts[:n_a], pts[n_a:n_ab]), "the joint is narrower than an empty strip the scan shows"
    assert seam_between(pts[:n_a], pts[n_a:n_ab], context=pts[n_ab:])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(n_ab), Evidence(0, 0, 0.8, "partition", 0.9, n_ab))
    imap.add_observation(np.arange(n_ab, len(pts)), Evidence(0, 1, 0.6, "unknown", 0.6, len(pts) - n_ab))
    resegment_plates(imap, pts)
    assert imap.owner[0] != imap.owner[n_a] and len(set(imap.owner[:n_a])) == 1 and len(set(imap.owner[n_a:n_ab])) == 1
    behind = np.c_[RNG.uniform(0, 1.8, 20000), RNG.normal(1.55, 0.003, 20000), RNG.uniform(0.1, 1.9, 20000)]
    pts = np.vstack([fronts[0], fronts[1], behind])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(n_ab), Evidence(0, 0, 0.8, "partition", 0.9, n_ab))
    imap.add_observation(np.arange(n_ab, len(pts)), Evidence(0, 1, 0.6, "unknown", 0.6, len(pts) - n_ab))
    assert not resegment_plates(imap, pts), "points spread behind the whole plate mark no joint"


def test_a_joint_seen_between_sparse_scan_columns_cuts_the_fronts_and_the_end_behind_is_a_plate_of_its_own():
    z = np.arange(0.1, 1.9, 0.012)

    def columns(xs, y):
        return np.array([[x, y + RNG.normal(0, 0.002), zz] for x in xs for zz in z])

    front_a = columns(np.arange(0.885, 0.0, -0.03), 1.52)
    front_b = columns(np.arange(0.975, 1.8, 0.03), 1.52)
    end = columns([0.895, 0.905], 1.545)
    pts = np.vstack([front_a, front_b, end])
    n_a, n_ab = len(front_a), len(front_a) + len(front_b)
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.8, "partition", 0.9, len(pts)))
    assert resegment_plates(imap, pts)
    owner = imap.owner
    assert len(set(owner[:n_a])) == 1 and len(set(owner[n_a:n_ab])) == 1 and owner[0] != owner[n_a]
    assert len(set(owner[n_ab:])) == 1 and owner[n_ab] not in (owner[0], owner[n_a]), "the end behind the joint"


def test_the_end_of_a_side_plate_set_back_beside_the_last_front_is_a_plate_of_its_own_but_a_front_edge_is_not():
    z = np.arange(0.1, 1.9, 0.012)

    def columns(xs, y):
        return np.array([[x, y + RNG.normal(0, 0.002), zz] for x in xs for zz in z])

    front = columns(np.arange(0.0, 0.885, 0.02), 1.52)
    end = columns([0.895, 0.905, 0.915], 1.545)
    pts = np.vstack([front, end])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.8, "partition", 0.9, len(pts)))
    assert resegment_plates(imap, pts)
    owner, n = imap.owner, len(front)
    end_owner = np.bincount(owner[n:]).argmax()
    assert len(set(owner[:n])) == 1 and end_owner != owner[0] and (owner[n:] == end_owner).mean() > 0.95
    imap = InstanceMap(len(front))
    imap.add_observation(np.arange(len(front)), Evidence(0, 0, 0.8, "partition", 0.9, len(front)))
    assert not resegment_plates(imap, front), "a plate alone keeps its edge"
    side = _plate([0.905, 1.56, 0.1], [0, 1.4, 0], [0, 0, 1.8], step=0.03)
    pts = np.vstack([front, end, side])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(front) + len(end)), Evidence(0, 0, 0.8, "partition", 0.9, len(front) + len(end)))
    s, _ = imap.add_observation(np.arange(len(front) + len(end), len(pts)), Evidence(0, 1, 0.8, "partition", 0.9, len(side)))
    resegment_plates(imap, pts)
    assert (imap.owner[n:n + len(end)] == s).mean() > 0.95, "the end seen beside the front goes to its side plate"
    assert (imap.owner[:n] != s).all()


def test_a_riser_the_wall_holds_is_a_hidden_run_and_lines_across_a_plate_standing_off_it_are_not():
    wall = np.c_[RNG.uniform(0, 3, 3000), RNG.normal(0, 0.003, 3000), RNG.uniform(0, 2.6, 3000)]
    riser = _pipe([1.1, 0.06, 0.3], [1.1, 0.06, 2.0], r=0.02)
    riser = riser[riser[:, 1] > 0.055]
    leaf = np.c_[RNG.uniform(2.0, 2.8, 1500), np.full(1500, 0.4) + RNG.normal(0, 0.003, 1500),
                 RNG.uniform(0.0, 2.0, 1500)]
    pts = np.vstack([wall, riser, leaf])
    n_r = 3000 + len(riser)
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(n_r), Evidence(0, 0, 0.9, "wall", 0.95, n_r))
    imap.add_observation(np.arange(n_r, len(pts)), Evidence(1, 0, 0.8, "unknown", 0.6, len(leaf)))
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    runs = hidden_runs(imap, pts, planes)
    assert len(runs) == 1
    on_riser = np.isin(runs[0], np.arange(3000, n_r))
    assert on_riser.all() and on_riser.sum() >= 0.75 * len(riser), "its bar (the axis growth takes the rest)"
    imap.owner[3000:n_r] = -1
    assert len(hidden_runs(imap, pts, planes)) == 1, "free points on the riser's axis are a hidden run too"
    imap.add_observation(np.arange(3000, n_r), Evidence(2, 0, 0.9, "pipe", 0.95, len(riser)))
    assert hidden_runs(imap, pts, planes) == [], "a run a pipe already holds is no hidden one"


def _sparse_riser(x, y, z0, z1, r=0.016, rng=None):
    """A riser seen as two scan lines either side of its axis, a point on each every 15-33 cm (metres)."""
    rng = RNG if rng is None else rng
    out, z = [], z0
    while z < z1:
        for side in (-1, 1):
            out.append([x + side * r, y + rng.normal(0, 0.004), z + rng.normal(0, 0.01)])
        z += rng.uniform(0.15, 0.33)
    return np.array(out)


def test_a_sparse_riser_is_a_plumb_column_and_a_leaf_seen_edge_on_or_a_plate_seen_across_are_not():
    rng = np.random.default_rng(11)
    riser = _sparse_riser(1.1, 0.06, 0.3, 2.6, rng=rng)
    edge = np.c_[np.full(30, 2.0) + rng.normal(0, 0.003, 30), np.full(30, 0.3), np.linspace(0.1, 2.0, 30)]
    plate = np.c_[rng.uniform(2.5, 2.9, 200), np.full(200, 0.3), rng.uniform(0.1, 2.0, 200)]
    pts = np.vstack([riser, edge, plate])
    cols = plumb_columns(pts, np.arange(len(pts)))
    assert len(cols) == 1 and set(cols[0].tolist()) == set(range(len(riser)))


def test_a_sparse_riser_a_crowded_wall_holds_is_a_hidden_run():
    rng = np.random.default_rng(12)
    wall = np.c_[rng.uniform(0, 3, 3000), rng.normal(0, 0.003, 3000), rng.uniform(0, 2.6, 3000)]
    clutter = np.c_[rng.uniform(0, 3, 2000), rng.uniform(0.2, 0.7, 2000), rng.uniform(0, 2.6, 2000)]
    riser = _sparse_riser(1.1, 0.06, 0.3, 2.6, rng=rng)
    pts = np.vstack([wall, riser, clutter])
    n_r = len(wall) + len(riser)
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(n_r), Evidence(0, 0, 0.9, "wall", 0.95, n_r))
    planes = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    runs = hidden_runs(imap, pts, planes)
    assert [sorted(r.tolist()) for r in runs] == [list(range(len(wall), n_r))], \
        "the wall's points off its plane are the riser; the free clutter around is no run"


def test_a_basin_instance_over_two_basins_is_cut_into_them_and_a_basin_seen_in_two_pieces_is_not():
    wall, basins = _basin_row()
    parts = [wall] + basins
    pts, imap = _imap(parts, "basin", cut=1)
    planes = WALL_Y0
    made = split_fixture_rows(imap, pts, planes)
    assert len(made) == 2 and all(imap.instances[i].label == "basin" for i in made)
    truth = _truth(parts)
    assert {int(np.bincount(imap.owner[truth == b][imap.owner[truth == b] >= 0]).argmax()) for b in (1, 2)} == set(made)
    one, one_map = _imap([basins[0][:75], basins[0][75:]], "basin", cut=2)
    assert split_fixture_rows(one_map, one, planes) == [], "pieces that fit one basin are left to be joined"


def test_a_run_gives_the_ceiling_strip_its_masks_took_back_to_the_ceiling_and_keeps_its_own_points():
    ceiling = np.c_[RNG.uniform(0, 3, 4000), RNG.uniform(0, 3, 4000), np.full(4000, 2.8) + RNG.normal(0, 0.003, 4000)]
    ceiling[:, 2] += np.clip(np.random.default_rng(7).normal(0, 0.008, 4000), -0.02, 0.02)
    run = _pipe([0.2, 1.5, 2.7], [2.8, 1.5, 2.7], r=0.025)
    pts = np.vstack([ceiling, run])
    strip = np.nonzero((np.abs(ceiling[:, 1] - 1.5) < 0.08))[0]
    imap = InstanceMap(len(pts))
    rest = np.setdiff1d(np.arange(4000), strip)
    c, _ = imap.add_observation(rest, Evidence(0, 0, 0.9, "ceiling", 0.95, len(rest)))
    held = np.concatenate([strip, np.arange(4000, len(pts))])
    p, _ = imap.add_observation(held, Evidence(1, 0, 0.9, "pipe", 0.95, len(held)))
    planes = np.array([[0.0, 0.0, 1.0, -2.8], [0.0, 0.0, 1.0, 0.0]])
    assert surface_points_back(imap, pts, planes) == {p: len(strip)}
    assert (imap.owner[strip] == c).all() and (imap.owner[4000:] == p).all()
    lone = InstanceMap(len(ceiling))
    s, _ = lone.add_observation(strip, Evidence(1, 0, 0.9, "pipe", 0.95, len(strip)))
    surface_points_back(lone, ceiling, planes)
    assert s not in lone.instances and (lone.owner[strip] < 0).all(), "a stripe of the ceiling alone: no pipe left"


def test_a_drop_named_pipe_with_its_head_making_most_of_it_still_gives_the_head_as_its_end():
    stub = _pipe([1.0, 1.0, 2.27], [1.0, 1.0, 2.12], r=0.015, step=0.03)
    head = RNG.normal(0, 0.012, (3 * len(stub), 3)) + [1.0, 1.0, 2.09]
    pts = np.vstack([stub, head])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.9, "pipe", 0.95, len(pts)))
    ends = drop_ends(imap, pts, ceiling_z=2.6)
    assert len(ends) == 1 and np.isin(np.arange(len(stub), len(pts)), ends[0]).mean() > 0.9


def test_the_core_of_an_unknown_is_its_largest_part_off_the_walls_and_a_flat_patch_has_none():
    wall, (basin, _) = _basin_row()
    crumbs = RNG.normal(0, 0.01, (8, 3)) + [1.5, 0.1, 1.0]
    pts, imap = _imap([wall, basin, crumbs], "unknown", cut=1)
    planes = WALL_Y0
    core = off_plane_core(imap, 0, pts, planes)
    assert core is not None and set(core.tolist()) <= set(range(len(wall), len(wall) + 150))
    assert len(core) >= 0.9 * len(basin)
    flat, flat_map = _imap([wall], "unknown", cut=1)
    assert off_plane_core(flat_map, 0, flat, planes) is None
    alone, alone_map = _imap([basin], "unknown", cut=1)
    assert off_plane_core(alone_map, 0, alone, planes) is None, "all of it off the wall: nothing to cut off"


def test_a_valve_a_mask_gave_to_its_pipe_bulges_from_the_run_and_a_drop_or_a_plain_run_does_not():
    from asbuilt.orchestrator.pipes import inline_bulges

    ceiling = np.array([[0.0, 0.0, 1.0, -3.0]])
    run = _pipe([0, 0, 2.6], [3.0, 0, 2.6], r=0.03)
    ang = RNG.uniform(-np.pi / 2, np.pi / 2, 20)
    body = np.column_stack([RNG.uniform(1.42, 1.58, 20), 0.06 * np.cos(ang), 2.6 + 0.06 * np.sin(ang)])
    lever = np.column_stack([np.linspace(1.5, 1.63, 8), np.zeros(8), np.full(8, 2.7)])
    drop = np.column_stack([np.full(12, 2.3), np.zeros(12), np.linspace(2.55, 2.35, 12)])
    slant = np.column_stack([np.linspace(0.5, 0.95, 24), np.linspace(0.03, 0.29, 24), np.full(24, 2.6)])
    pts = np.vstack([run, body, lever, drop, slant])
    imap = InstanceMap(len(pts))
    pipe, _ = imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.9, "pipe", 0.95, len(pts)))
    found = inline_bulges(imap, pts, ceiling)
    assert len(found) == 1 and found[0]["instance"] == pipe
    x = pts[found[0]["points"], 0]
    assert 1.4 < x.min() and x.max() < 1.7, "the valve's stretch, not the drop's nor the slanting branch's"
    assert set(range(len(run), len(run) + len(body) + len(lever))) <= set(found[0]["points"].tolist())
    plain = _pipe([0, 0, 2.6], [3.0, 0, 2.6], r=0.03)
    plain_map = InstanceMap(len(plain))
    plain_map.add_observation(np.arange(len(plain)), Evidence(0, 0, 0.9, "pipe", 0.95, len(plain)))
    assert inline_bulges(plain_map, plain, ceiling) == []


def test_a_sparsely_scanned_valve_with_its_rows_6_cm_apart_and_one_near_the_run_end_still_bulges():
    from asbuilt.orchestrator.pipes import inline_bulges

    ceiling = np.array([[0.0, 0.0, 1.0, -3.0]])
    run = _pipe([0, 0, 2.6], [1.0, 0, 2.6], r=0.02, step=0.04, lines=3)
    rows = np.array([0.78, 0.84, 0.90])
    ang = np.array([-0.6, 0.0, 0.6])
    body = np.array([[x, 0.05 * np.cos(a), 2.6 + 0.05 * np.sin(a)] for x in rows for a in ang])
    pts = np.vstack([run, body])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.9, "pipe", 0.95, len(pts)))
    found = inline_bulges(imap, pts, ceiling)
    assert len(found) == 1
    assert set(range(len(run), len(pts))) <= set(found[0]["points"].tolist())
    assert inline_bulges(imap, pts, ceiling, gap_m=0.04) == [], "rows 6 cm apart part at a 4 cm gap"
    assert inline_bulges(imap, pts, ceiling, end_margin_m=0.1) == [], "its last row lies 6 cm from the run's end"


def test_a_mains_valve_bulges_though_its_handwheel_stands_out_past_the_reach_and_a_plain_main_does_not():
    from asbuilt.orchestrator.pipes import inline_bulges

    rng = np.random.default_rng(31)
    ceiling = np.array([[0.0, 0.0, 1.0, -3.0]])
    main = _pipe([0, 0, 2.5], [2.0, 0, 2.5], r=0.05, step=0.03, lines=7, rng=rng)
    ang = rng.uniform(-np.pi / 2, np.pi / 2, 40)
    body = np.column_stack([rng.uniform(0.9, 1.18, 40), 0.09 * np.cos(ang), 2.5 + 0.09 * np.sin(ang)])
    wheel = np.column_stack([rng.normal(1.04, 0.01, 6), rng.normal(0, 0.01, 6), np.linspace(2.6, 2.69, 6)])
    pts = np.vstack([main, body, wheel])
    imap = InstanceMap(len(pts))
    pipe, _ = imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.9, "pipe", 0.95, len(pts)))
    (found,) = inline_bulges(imap, pts, ceiling)
    x = pts[found["points"], 0]
    assert found["instance"] == pipe and 0.85 < x.min() and x.max() < 1.25
    plain = InstanceMap(len(main))
    plain.add_observation(np.arange(len(main)), Evidence(0, 0, 0.9, "pipe", 0.95, len(main)))
    assert inline_bulges(plain, main, ceiling) == [], "the far side of a main seen from one side is no bulge"


def test_a_valve_past_a_runs_end_between_it_and_a_stub_nobody_holds_still_bulges():
    from asbuilt.orchestrator.pipes import inline_bulges

    ceiling = np.array([[0.0, 0.0, 1.0, -3.0]])
    run = _pipe([0, 0, 2.6], [1.0, 0, 2.6], r=0.03)
    ang = RNG.uniform(-np.pi / 2, np.pi / 2, 24)
    body = np.column_stack([RNG.uniform(1.04, 1.16, 24), -0.065 * np.cos(ang), 2.6 + 0.065 * np.sin(ang)])
    stub = _pipe([1.2, 0, 2.6], [1.4, 0, 2.6], r=0.03)
    pts = np.vstack([run, body, stub])
    imap = InstanceMap(len(pts))
    pipe, _ = imap.add_observation(np.arange(len(run)), Evidence(0, 0, 0.9, "pipe", 0.95, len(run)))
    found = inline_bulges(imap, pts, ceiling)
    assert len(found) == 1 and found[0]["instance"] == pipe
    assert set(range(len(run), len(run) + len(body))) <= set(found[0]["points"].tolist())
    assert inline_bulges(imap, pts, ceiling, past_m=0.0) == [], "within the run's own length there is no bulge"


def test_a_row_of_fronts_is_cut_where_a_side_only_the_splat_holds_abuts_it_and_not_at_a_level_layer():
    from asbuilt.orchestrator.plates import hidden_plates

    fronts = [_plate([x, 1.52, 0.1], [0.88, 0, 0], [0, 0, 1.8], step=0.06) for x in (0.0, 0.92)]
    side = _plate([0.9, 0.0, 0.1], [0, 1.5, 0], [0, 0, 1.8], step=0.03, noise=0.002)
    wall = _plate([0.0, -0.01, 0.1], [1.8, 0, 0], [0, 0, 1.8], step=0.03, noise=0.002)
    row, imap = _imap([np.vstack(fronts)], "partition", cut=1)
    seen = np.vstack([row, wall])
    means = np.vstack([row, wall, side])
    normals = np.repeat([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], [len(row), len(wall), len(side)], axis=0)
    hidden = hidden_plates(means, normals, seen, row)
    assert len(hidden) == 1 and np.allclose(hidden[0][:, 0], 0.9, atol=0.01), "only the side is unseen by the scan"
    rng = np.random.default_rng(5)
    layer = np.c_[rng.uniform(0.0, 0.85, 400), rng.uniform(1.05, 1.45, 400), rng.uniform(0.44, 0.46, 400)]
    level = hidden_plates(np.vstack([means, layer]), np.vstack([normals, np.tile([1.0, 0.0, 0.0], (400, 1))]),
                          seen, row)
    assert len(level) == 1 and np.allclose(level[0][:, 0], 0.9, atol=0.01), \
        "upright Gaussians lying at one height in the cubicle make a level plane, no plate that cuts the fronts"
    assert resegment_plates(imap, row) == [], "a row of fronts with a joint under the scan's spacing reads as one"
    resegment_plates(imap, row, hidden=hidden)
    assert _matched(imap, _truth(fronts)) == 2
    assert hidden_plates(means[: len(seen)], normals[: len(seen)], seen, row) == []


def test_basins_share_out_the_rims_of_one_unnamed_mask_over_the_row_by_nearness_while_the_whole_fits_one():
    def bowl(x0):
        ang = RNG.uniform(0, np.pi, 300)
        return np.c_[x0 + 0.25 * np.cos(ang), 0.1 + 0.15 * np.sin(ang), 0.8 + RNG.uniform(-0.1, 0.05, 300)]

    def rim(x0):
        return np.c_[RNG.uniform(x0 - 0.28, x0 + 0.28, 120), np.full(120, 0.45), RNG.uniform(0.75, 0.85, 120)]

    wall = np.c_[RNG.uniform(0, 2, 2000), np.zeros(2000), RNG.uniform(0, 2, 2000)]
    parts = [wall, bowl(0.5), bowl(1.2), rim(0.5), rim(1.2)]
    far = np.c_[np.full(80, 1.9), np.full(80, 0.45), np.linspace(0.3, 1.5, 80)]
    pts = np.vstack(parts + [far])
    imap = InstanceMap(len(pts))
    bounds = np.cumsum([0] + [len(p) for p in parts + [far]])
    imap.add_observation(np.arange(bounds[0], bounds[1]), Evidence(0, 0, 0.9, "wall", 0.95, 2000))
    imap.add_observation(np.arange(bounds[1], bounds[2]), Evidence(0, 1, 0.9, "basin", 0.95, 300))
    imap.add_observation(np.arange(bounds[2], bounds[3]), Evidence(0, 2, 0.9, "basin", 0.95, 300))
    rims = np.r_[np.arange(bounds[3], bounds[5]), np.arange(bounds[5], bounds[6])]
    imap.add_observation(rims, Evidence(1, 0, 0.8, "unknown", 0.6, len(rims)))
    grow_fixtures(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]))
    left, right = int(imap.owner[bounds[1]]), int(imap.owner[bounds[2]])
    assert (imap.owner[bounds[3]:bounds[4]] == left).all() and (imap.owner[bounds[4]:bounds[5]] == right).all()
    assert (imap.owner[bounds[5]:] != left).all() and (imap.owner[bounds[5]:] != right).all(), (
        "a riser beyond the basins stays out: it would make the basin larger than one fixture")


def test_two_pieces_of_a_riser_join_across_the_stretch_an_unknown_held_but_not_across_a_valve_or_a_short_joint():
    from asbuilt.orchestrator.pipes import bridge_runs

    wall = np.array([[0.0, 1.0, 0.0, 0.0]])
    riser = _pipe([1.0, 0.07, 0.3], [1.0, 0.07, 2.6], r=0.015, step=0.03, lines=3)
    z = riser[:, 2]
    low, mid, high = np.flatnonzero(z < 1.2), np.flatnonzero((z >= 1.2) & (z <= 1.7)), np.flatnonzero(z > 1.7)
    mirror = np.column_stack([RNG.uniform(1.1, 1.6, 200), np.full(200, 0.02), RNG.uniform(1.2, 1.7, 200)])
    pts = np.vstack([riser, mirror])
    imap = InstanceMap(len(pts))
    a, _ = imap.add_observation(low, Evidence(0, 0, 0.9, "pipe", 0.95, len(low)))
    b, _ = imap.add_observation(high, Evidence(1, 0, 0.9, "pipe", 0.95, len(high)))
    unk, _ = imap.add_observation(np.r_[mid, np.arange(len(riser), len(pts))], Evidence(2, 0, 0.9, "unknown", 0.6, 1))
    assert bridge_runs(imap, pts, wall) == [(a, b, len(mid))]
    assert set(imap.points_of(a).tolist()) == set(range(len(riser)))
    assert len(imap.points_of(unk)) == 200, "the unknown keeps what lies off the riser's axis"
    held = InstanceMap(len(pts))
    held.add_observation(low, Evidence(0, 0, 0.9, "pipe", 0.95, len(low)))
    held.add_observation(high, Evidence(1, 0, 0.9, "pipe", 0.95, len(high)))
    held.add_observation(mid, Evidence(2, 0, 0.9, "valve", 0.95, len(mid)))
    assert bridge_runs(held, pts, wall) == [], "a device between them is a joint"
    short = np.flatnonzero((z < 1.2) | (z > 1.3))
    near = InstanceMap(len(pts))
    near.add_observation(short[z[short] < 1.2], Evidence(0, 0, 0.9, "pipe", 0.95, 1))
    near.add_observation(short[z[short] > 1.3], Evidence(1, 0, 0.9, "pipe", 0.95, 1))
    assert bridge_runs(near, pts, wall) == [], "a 10 cm gap is a joint's, not a stretch a mask took"


def test_touching_pieces_pair_a_weak_piece_with_the_named_fixture_it_touches_never_a_surface_or_another_piece():
    from asbuilt.orchestrator.recut import touching_pieces

    g = np.arange(0.0, 0.8, 0.05)
    plate = np.array([[x, 0.0, z] for x in g for z in g])
    wall = plate + [0.0, 0.9, 0.0]
    far = plate[:40] + [3.0, 0.0, 0.0]
    xyz = np.vstack([plate, wall, far])
    imap = InstanceMap(len(xyz))
    half = len(plate) // 2
    a, _ = imap.add_observation(np.arange(half), Evidence(0, 0, 0.8, "unknown", 0.6, half))
    b, _ = imap.add_observation(np.arange(half, len(plate)), Evidence(0, 1, 0.8, "door", 0.9, len(plate) - half))
    w, _ = imap.add_observation(np.arange(len(plate), 2 * len(plate)), Evidence(0, 2, 0.9, "wall", 0.95, len(plate)))
    f, _ = imap.add_observation(np.arange(2 * len(plate), len(xyz)), Evidence(0, 3, 0.8, "unknown", 0.6, 40))
    assert touching_pieces(imap, xyz, {a, f}) == [(a, b)], "the far piece touches nothing"
    assert touching_pieces(imap, xyz, {a, b, f}) == [], "a weak door is no host"
    near_wall = xyz.copy()
    near_wall[len(plate):2 * len(plate), 1] = 0.06
    assert touching_pieces(imap, near_wall, {a, f}) == [(a, b)], "a wall beside a piece is no host"
    assert touching_pieces(imap, xyz, {a, f}, min_points=half + 1) == []


def test_the_edge_of_a_side_seen_end_on_against_a_front_is_a_plate_of_its_own_but_a_short_or_wide_strip_is_not():
    z = np.arange(0.18, 1.98, 0.03)
    front = _plate([0.0, 3.13, 0.18], [0.9, 0, 0], [0, 0, 1.8], step=0.03, noise=0.002)
    edge = np.c_[np.full(len(z), 0.86), 3.15 + RNG.normal(0, 0.002, len(z)), z]
    pts = np.vstack([front, edge])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.8, "partition", 0.95, len(pts)))
    assert resegment_plates(imap, pts)
    n = len(front)
    assert len(set(imap.owner[n:])) == 1 and imap.owner[n] != np.bincount(imap.owner[:n]).argmax()
    assert imap.instances[int(imap.owner[n])].label == "partition", "the edge keeps the evidence of the plate"
    assert not merge_coplanar_fragments(imap, pts, apart=lambda a, b: seam_between(pts[imap.points_of(a)],
                                                                                     pts[imap.points_of(b)]))
    short = edge[z < 0.6]
    wide = np.vstack([edge[z < 1.0] - [dx, 0, 0] for dx in (0.0, 0.05, 0.1)])
    for extra in (short, wide):
        pts = np.vstack([front, extra])
        imap = InstanceMap(len(pts))
        imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.8, "partition", 0.95, len(pts)))
        assert not resegment_plates(imap, pts)


def test_an_edge_spread_wider_than_the_reach_of_its_line_keeps_its_own_points():
    from asbuilt.orchestrator.plates import PlateSettings, proud_edges

    z = np.arange(0.0, 1.5, 0.03)
    p = np.vstack([np.c_[np.full(len(z), x), np.full(len(z), 0.02), z] for x in (0.0, 0.03)])
    d = np.full(len(p), 0.02)
    (edge,) = proud_edges(p, d, np.ones(len(p), bool), PlateSettings())
    assert len(edge) == len(p), "both columns, 1.5 cm either side of the line, are the edge"


def test_the_two_faces_of_a_screen_seen_each_from_its_side_are_one_plate_but_fronts_in_a_row_and_a_side_end_are_not():
    near_face = _plate([2.0, 4.8, 0.45], [0, 0.16, 0], [0, 0, 0.9])
    far_face = _plate([2.025, 4.96, 0.45], [0, 0.29, 0], [0, 0, 0.9])
    assert two_faces(near_face, far_face)
    assert seam_between(near_face, far_face), "each face reads as seen into a seam of the other"
    fronts = [_plate([x0, 1.52, 0.1], [x1 - x0, 0, 0], [0, 0, 1.8]) for x0, x1 in ((0.0, 0.885), (0.915, 1.8))]
    assert not two_faces(*fronts), "coplanar: two plates of a row"
    side_end = _plate([0.89, 1.545, 0.1], [0.02, 0, 0], [0, 0, 1.8], step=0.01)
    assert not two_faces(fronts[0], side_end), "a plate's end behind a joint is narrow"
    upper = _plate([2.025, 4.96, 1.2], [0, 0.29, 0], [0, 0, 0.3])
    assert not two_faces(near_face, upper), "they overlap over little of their height"


def test_a_screen_strip_named_pipe_in_the_screen_s_plane_goes_to_the_screen_but_a_riser_beside_it_stays():
    from asbuilt.orchestrator.plates import bars_in_plates

    screen = _plate([2.0, 4.8, 0.45], [0, 0.3, 0], [0, 0, 0.9])
    strip = _plate([2.0, 5.13, 0.47], [0, 0.12, 0], [0, 0, 0.85], step=0.03)
    riser = np.array([[2.06 + 0.015 * np.cos(t), 4.9 + 0.015 * np.sin(t), z] for z in np.arange(0.3, 1.4, 0.03)
                      for t in np.linspace(np.pi / 2, 3 * np.pi / 2, 5)])
    parts = [screen, strip, riser]
    pts = np.vstack(parts)
    truth = _truth(parts)
    imap = InstanceMap(len(pts))
    ids = [imap.add_observation(np.nonzero(truth == k)[0], Evidence(k, 0, 0.8, lab, 0.9, int((truth == k).sum())))[0]
           for k, lab in enumerate(["partition", "pipe", "pipe"])]
    assert bars_in_plates(imap, pts) == [(ids[0], ids[1])]
    assert set(imap.owner[truth == 1].tolist()) == {ids[0]} and set(imap.owner[truth == 2].tolist()) == {ids[2]}


def test_fronts_with_no_joint_the_scan_resolves_are_parted_by_the_end_of_a_side_seen_as_a_line_between_them():
    front_a = _plate([0.0, 1.52, 0.15], [0.9, 0, 0], [0, 0, 1.9], step=0.03)
    front_b = _plate([0.915, 1.52, 0.15], [0.9, 0, 0], [0, 0, 1.9], step=0.03)
    z = np.arange(0.6, 2.05, 0.012)
    end = np.vstack([np.c_[np.full(len(z), x), np.full(len(z), 1.535), z] for x in (0.899, 0.911)])
    end += RNG.normal(0, 0.002, end.shape)
    assert not seam_between(front_a, front_b), "the scan shows no joint between them"
    assert seam_between(front_a, front_b, cutters=[end])
    along = np.c_[np.linspace(0.2, 1.6, 120), np.full(120, 1.535), np.full(120, 1.0)] + RNG.normal(0, 0.003, (120, 3))
    assert not seam_between(front_a, front_b, cutters=[along]), "a level line along both fronts parts nothing"


def test_ends_touching_through_a_third_join_into_one_whatever_their_order():
    from asbuilt.orchestrator.plates import join_touching

    pts = np.vstack([np.array([[x, 0.0, z] for z in np.arange(0.0, 1.0, 0.05)]) for x in (0.0, 0.2, 0.1, 1.0)])
    ends = [np.arange(0, 20), np.arange(20, 40), np.arange(40, 60), np.arange(60, 80)]
    for order in ([0, 1, 2, 3], [2, 0, 1, 3], [3, 1, 0, 2]):
        got = join_touching(pts, [ends[k] for k in order], 0.12)
        assert sorted(sorted(g.tolist()) for g in got) == [list(range(60)), list(range(60, 80))], order
