"""Back-projection, frame transforms, visible scan-point assignment and instance merging on constructed geometry."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core import cameras
from asbuilt.orchestrator.lifting import (
    Evidence,
    InstanceMap,
    Similarity,
    assign_mask_points,
    backproject_pixels,
    project_points,
    touches_border,
    visible_pixels,
)


def _plane_depth(cam, z_world: float) -> np.ndarray:
    """Exact depth (H, W) of the plane z = z_world seen by a camera looking straight down +z from z = 0."""
    return np.full((cam.height, cam.width), z_world - cam.position[2], np.float32)


def _camera_down_z(w=64, h=48):
    return cameras.look_at([0, 0, 0], [0, 0, 1], up=[0, -1, 0], width=w, height=h, fov_deg=60)


def test_pixel_backprojects_onto_the_scan_point_it_sees():
    cam = _camera_down_z()
    rng = np.random.default_rng(1)
    scan = np.column_stack([rng.uniform(-1, 1, 500), rng.uniform(-1, 1, 500), np.full(500, 2.0)])
    uv, z = project_points(cam.K_array, cam.world_to_camera_array, scan)
    k = int(np.argmin(np.hypot(uv[:, 0] - 40.3, uv[:, 1] - 20.7)))
    u, v = int(np.floor(uv[k, 0])), int(np.floor(uv[k, 1]))
    mask = np.zeros((cam.height, cam.width), bool)
    mask[v, u] = True
    p = backproject_pixels(cam.K_array, cam.world_to_camera_array, _plane_depth(cam, 2.0), mask)
    assert p.shape == (1, 3)
    assert p[0, 2] == pytest.approx(2.0)
    nearest = int(np.argmin(np.linalg.norm(scan - p[0], axis=1)))
    assert nearest == k
    pixel = 2.0 / cam.K_array[0, 0]
    assert np.linalg.norm(scan[k] - p[0]) < pixel


def test_assignment_takes_visible_points_in_the_mask_and_skips_occluded_ones():
    cam = _camera_down_z()
    g = np.linspace(-0.8, 0.8, 30)
    front = np.array([[x, y, 2.0] for x in g for y in g])
    behind = front.copy()
    behind[:, 2] = 3.0
    scan = np.vstack([front, behind])
    depth = _plane_depth(cam, 2.0)
    mask = np.zeros((cam.height, cam.width), bool)
    mask[:, : cam.width // 2] = True
    (pts,) = assign_mask_points(mask[None], visible_pixels(cam.K_array, cam.world_to_camera_array, depth, scan, abs_tol=0.05))
    assert len(pts) > 0
    assert (pts < len(front)).all(), "points behind the visible surface must not be assigned"
    uv, _ = project_points(cam.K_array, cam.world_to_camera_array, scan[pts])
    assert (uv[:, 0] < cam.width // 2).all()
    uv_all, _ = project_points(cam.K_array, cam.world_to_camera_array, front)
    inside = (uv_all[:, 0] >= 0) & (uv_all[:, 0] < cam.width // 2) & (uv_all[:, 1] >= 0) & (uv_all[:, 1] < cam.height)
    assert set(pts.tolist()) == set(np.nonzero(inside)[0].tolist())


def test_similarity_maps_cameras_so_projections_agree_in_both_frames():
    ang = np.deg2rad(30)
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    sim = Similarity(2.5, R, np.array([1.0, -2.0, 0.5]))
    cam = cameras.look_at([0.2, -3, 1], [0, 0, 1], width=80, height=60, fov_deg=70)
    pts_splat = np.random.default_rng(2).uniform(-1, 1, (50, 3)) + [0, 0, 1]
    pts_cloud = sim.to_cloud(pts_splat)
    np.testing.assert_allclose(sim.to_splat(pts_cloud), pts_splat, atol=1e-9)
    T_cloud = sim.camera_to_cloud(cam.world_to_camera_array)
    uv_s, z_s = project_points(cam.K_array, cam.world_to_camera_array, pts_splat)
    uv_c, z_c = project_points(cam.K_array, T_cloud, pts_cloud)
    np.testing.assert_allclose(uv_s, uv_c, atol=1e-6)
    np.testing.assert_allclose(z_c, sim.scale * z_s, rtol=1e-9)
    R_c = T_cloud[:3, :3]
    np.testing.assert_allclose(R_c @ R_c.T, np.eye(3), atol=1e-9)


def test_touches_border():
    m = np.zeros((10, 10), bool)
    m[3:6, 3:6] = True
    assert not touches_border(m)
    m[0, 4] = True
    assert touches_border(m)


def _ev(view, mask, label, prob=0.95, score=0.9, n=0):
    return Evidence(view=view, mask=mask, score=score, label=label, probability=prob, n_points=n)


def test_overlapping_observations_of_one_object_merge_into_one_instance():
    m = InstanceMap(100)
    a, d1 = m.add_observation(np.arange(0, 40), _ev(0, 0, "door"))
    b, d2 = m.add_observation(np.arange(20, 60), _ev(1, 3, "door"))
    assert (d1, d2) == ("new", "merged")
    assert a == b
    assert set(m.points_of(a).tolist()) == set(range(60))
    assert m.instances[a].views == [0, 1]


def test_disjoint_observations_stay_separate_and_each_point_has_one_owner():
    m = InstanceMap(100)
    a, _ = m.add_observation(np.arange(0, 30), _ev(0, 0, "light"))
    b, _ = m.add_observation(np.arange(50, 80), _ev(0, 1, "light"))
    c, _ = m.add_observation(np.arange(25, 35), _ev(1, 0, "vent", prob=0.99, score=0.95))
    assert len({a, b, c}) == 3
    owners = [m.owner[i] for i in range(100)]
    for i in range(25, 35):
        assert owners[i] == c, "the stronger observation wins contested points"
    total = sum(len(m.points_of(i)) for i in m.instances)
    assert total == int((m.owner >= 0).sum())


def test_conflicting_labels_on_the_same_points_merge_and_vote():
    m = InstanceMap(50)
    a, _ = m.add_observation(np.arange(0, 40), _ev(0, 0, "window", prob=0.6, score=0.8))
    b, dec = m.add_observation(np.arange(0, 40), _ev(1, 0, "door", prob=0.95, score=0.9))
    assert a == b and dec == "merged_conflicting_label"
    assert m.instances[a].label == "door"
    assert m.instances[a].confident(0.7, 0.9)


def test_prune_and_checkpoint_round_trip():
    m = InstanceMap(30)
    a, _ = m.add_observation(np.arange(0, 20), _ev(0, 0, "pipe"))
    b, _ = m.add_observation(np.arange(25, 28), _ev(0, 1, "valve"))
    assert m.prune(5) == [b]
    assert (m.owner[25:28] == -1).all()
    meta, arrays = m.state()
    m2 = InstanceMap.from_state(meta, arrays)
    assert list(m2.instances) == [a]
    np.testing.assert_array_equal(m2.owner, m.owner)
    assert m2.instances[a].label == "pipe"


def test_prune_keeps_small_instances_it_is_told_to_above_their_own_floor():
    m = InstanceMap(40)
    head, _ = m.add_observation(np.arange(0, 6), _ev(0, 0, "sprinkler"))
    speck, _ = m.add_observation(np.arange(10, 13), _ev(0, 1, "sprinkler"))
    sliver, _ = m.add_observation(np.arange(20, 26), _ev(0, 2, "wall"))
    dropped = m.prune(15, min_small=5, small_ok=lambda inst: inst.label == "sprinkler")
    assert sorted(dropped) == sorted([speck, sliver]) and list(m.instances) == [head]


def test_coplanar_touching_fragments_of_one_label_join_but_perpendicular_ones_do_not():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    g = np.linspace(0, 1, 15)
    left = np.array([[x, 0.0, z] for x in g for z in g])            # door half in the plane y = 0
    right = left + [1.02, 0, 0]                                      # its other half, touching
    side = np.array([[0.0, y, z] for y in g[1:] for z in g])         # perpendicular wall piece at x = 0
    far = left + [4.0, 0, 0]                                         # coplanar but far away
    xyz = np.vstack([left, right, side, far])
    n = len(left)
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, n), _ev(0, 0, "door"))
    b, _ = m.add_observation(np.arange(n, 2 * n), _ev(1, 0, "door"))
    c, _ = m.add_observation(np.arange(2 * n, 2 * n + len(side)), _ev(1, 1, "door"))
    d, _ = m.add_observation(np.arange(2 * n + len(side), len(xyz)), _ev(2, 0, "door"))
    pairs = merge_coplanar_fragments(m, xyz)
    assert len(pairs) == 1 and set(pairs[0]) == {a, b}
    kept = pairs[0][0]
    assert len(m.points_of(kept)) == 2 * n
    assert set(m.instances) == {kept, c, d}
    assert m.instances[kept].views == [0, 1]


def test_a_strip_along_a_plates_edge_joins_it_though_its_own_plane_is_unsure_and_a_perpendicular_strip_does_not():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    g = np.linspace(0, 1, 20)
    plate = np.array([[x, 0.0, z] for x in g for z in g])                # a door leaf in the plane y = 0
    z = np.linspace(0, 1, 30)
    edge = np.c_[np.full(30, 1.02), 0.004 * np.sin(7 * z), z]          # a strip along its edge, in its plane
    across = np.c_[np.full(30, -0.02), np.linspace(0.02, 0.3, 30), np.full(30, 0.5)]   # a strip leaving it
    xyz = np.vstack([plate, edge, across])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(len(plate)), _ev(0, 0, "door"))
    b, _ = m.add_observation(np.arange(len(plate), len(plate) + 30), _ev(1, 0, "door"))
    c, _ = m.add_observation(np.arange(len(plate) + 30, len(xyz)), _ev(2, 0, "door"))
    assert merge_coplanar_fragments(m, xyz) == [(a, b)]
    assert c in m.instances and len(m.points_of(a)) == len(plate) + 30


def test_a_fragment_strewn_over_two_plates_gives_each_its_own_part_and_does_not_join_them():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    rng = np.random.default_rng(11)
    g = np.linspace(0, 0.8, 20)
    left = np.array([[x, 0.0, z] for x in g for z in g])               # one cubicle front
    right = left + [1.8, 0, 0]                                          # another, a front's width further on
    strewn = np.vstack([rng.uniform([0.1, -0.005, 0.1], [0.7, 0.005, 0.7], (25, 3)),
                        rng.uniform([1.9, -0.005, 0.1], [2.5, 0.005, 0.7], (25, 3))])
    xyz = np.vstack([left, right, strewn])
    n = len(left)
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, n), _ev(0, 0, "partition"))
    b, _ = m.add_observation(np.arange(n, 2 * n), _ev(1, 0, "partition"))
    c, _ = m.add_observation(np.arange(2 * n, len(xyz)), _ev(2, 0, "partition"))
    merge_coplanar_fragments(m, xyz)
    assert a in m.instances and b in m.instances and a != b
    assert set(m.points_of(a).tolist()) == set(range(n)) | set(range(2 * n, 2 * n + 25))
    assert set(m.points_of(b).tolist()) == set(range(n, 2 * n)) | set(range(2 * n + 25, len(xyz)))
    assert c not in m.instances or not len(m.points_of(c))


def test_overlapping_finds_the_instance_a_mask_continues_and_truncated_views_weigh_less():
    m = InstanceMap(100)
    a, _ = m.add_observation(np.arange(0, 40), _ev(0, 0, "door", prob=0.7))
    assert m.overlapping(np.arange(30, 45)) == a
    assert m.overlapping(np.arange(60, 80)) is None
    m.add_observation(np.arange(0, 30), Evidence(1, 0, 0.9, "window", 0.75, 30, truncated=True))
    assert m.instances[a].label == "door", "a truncated view of part of the object must not outvote a full one"


def test_a_large_later_mask_does_not_swallow_a_small_part():
    m = InstanceMap(200)
    door, _ = m.add_observation(np.arange(50, 80), _ev(0, 0, "door", prob=0.7, score=0.8))
    wall, _ = m.add_observation(np.arange(0, 200), _ev(1, 0, "wall", prob=0.97, score=0.95))
    assert door != wall
    assert set(m.points_of(door).tolist()) == set(range(50, 80))
    assert len(m.points_of(wall)) == 170


def test_collinear_touching_pipe_fragments_join_but_parallel_offset_pipes_do_not():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 60)

    def pipe(x0, y, z):
        ang = rng.uniform(0, 2 * np.pi, len(t))
        return np.column_stack([x0 + t, y + 0.02 * np.cos(ang), z + 0.02 * np.sin(ang)])

    a_pts, b_pts, c_pts = pipe(0, 0, 2.5), pipe(1.05, 0, 2.5), pipe(0, 0.3, 2.5)
    xyz = np.vstack([a_pts, b_pts, c_pts])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, 60), _ev(0, 0, "pipe"))
    b, _ = m.add_observation(np.arange(60, 120), _ev(1, 0, "pipe"))
    c, _ = m.add_observation(np.arange(120, 180), _ev(1, 1, "pipe"))
    pairs = merge_coplanar_fragments(m, xyz)
    assert [set(p) for p in pairs] == [{a, b}]
    assert c in m.instances


def test_grazing_floor_points_are_assigned_but_points_behind_an_edge_are_not():
    from asbuilt.orchestrator.lifting import depth_slope

    cam = cameras.look_at([0, 0, 1.5], [0, 6, 0.2], width=40, height=30, fov_deg=80)
    g = np.linspace(-3, 3, 120)
    floor = np.array([[x, y, 0.0] for x in g for y in np.linspace(0.5, 8, 200)])
    # exact depth of the floor at each pixel centre: intersect the pixel ray with z = 0
    K, T = cam.K_array, cam.world_to_camera_array
    vv, uu = np.mgrid[0:cam.height, 0:cam.width]
    rays_cam = np.stack([(uu + 0.5 - K[0, 2]) / K[0, 0], (vv + 0.5 - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1)
    rays_w = rays_cam @ T[:3, :3]
    t = -cam.position[2] / rays_w[..., 2]
    depth = np.where(t > 0, t, np.nan).astype(np.float32)
    full = np.ones((1, cam.height, cam.width), bool)
    (pts,) = assign_mask_points(full, visible_pixels(K, T, depth, floor, abs_tol=0.01, rel_tol=0.0))
    uv, z = project_points(K, T, floor)
    inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    assert len(pts) > 0.95 * inside.sum(), "slope slack keeps a grazing floor's points"
    step = np.full((30, 40), 2.0, np.float32)
    step[:, 20:] = 5.0
    s = depth_slope(step)
    assert s.max() == 0.0, "a depth edge is not a slope"


def _tube(rng, start, end, radius, n):
    """(n, 3) points on the surface of a cylinder from start to end (metres)."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = (end - start) / np.linalg.norm(end - start)
    u = np.cross(d, [0, 0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    t = rng.uniform(0, 1, n)[:, None]
    ang = rng.uniform(0, 2 * np.pi, n)[:, None]
    return start + t * (end - start) + radius * (np.cos(ang) * u + np.sin(ang) * v)


def test_a_main_pipe_is_cut_at_a_tee_and_its_segments_do_not_rejoin():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments, split_pipes_at_junctions

    rng = np.random.default_rng(5)
    main = _tube(rng, [0, 0, 2.8], [4, 0, 2.8], 0.05, 800)
    branch = _tube(rng, [1.5, 0.0, 2.95], [1.5, 2.0, 2.95], 0.02, 300)
    plain = _tube(rng, [0, 2.5, 2.8], [4, 2.5, 2.8], 0.05, 800)
    riser = _tube(rng, [3.0, 2.8, 0.3], [3.0, 2.8, 2.8], 0.02, 300)
    xyz = np.vstack([main, branch, plain, riser])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, 800), _ev(0, 0, "pipe"))
    b, _ = m.add_observation(np.arange(800, 1100), _ev(0, 1, "pipe"))
    c, _ = m.add_observation(np.arange(1100, 1900), _ev(0, 2, "pipe"))
    m.add_observation(np.arange(1900, 2200), _ev(0, 3, "pipe"))
    cut = split_pipes_at_junctions(m, xyz)
    assert [p[0] for p in cut] == [a], "a riser ending 30 cm beside the plain pipe is no tee on it"
    new = cut[0][1]
    xa, xn = xyz[m.points_of(a), 0], xyz[m.points_of(new), 0]
    assert (xa.max() <= 1.5 + 1e-9 or xa.min() >= 1.5 - 1e-9) and (xn.max() <= 1.5 + 1e-9 or xn.min() >= 1.5 - 1e-9)
    assert len(m.points_of(a)) + len(m.points_of(new)) == 800
    assert len(m.points_of(c)) == 800 and len(m.points_of(b)) == 300
    assert merge_coplanar_fragments(m, xyz) == []
    assert {a, new, b, c} <= set(m.instances)


def test_a_valve_on_a_main_cuts_it_but_a_patch_named_a_valve_above_a_branch_does_not():
    from asbuilt.orchestrator.lifting import split_pipes_at_junctions

    rng = np.random.default_rng(8)
    main = _tube(rng, [0, 0, 2.5], [3, 0, 2.5], 0.025, 600)
    valve = rng.normal([1.2, 0, 2.53], [0.04, 0.03, 0.035], (60, 3))      # body, stem and lever on the main
    branch = _tube(rng, [0, 1, 2.6], [3, 1, 2.6], 0.012, 600)
    patch = rng.normal([2.0, 1.02, 2.72], [0.04, 0.04, 0.01], (50, 3))    # ceiling and a bit of branch, 12 cm up
    xyz = np.vstack([main, valve, branch, patch])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, 600), _ev(0, 0, "pipe"))
    m.add_observation(np.arange(600, 660), _ev(0, 1, "valve"))
    b, _ = m.add_observation(np.arange(660, 1260), _ev(0, 2, "pipe"))
    m.add_observation(np.arange(1260, 1310), _ev(0, 3, "valve"))
    cut = split_pipes_at_junctions(m, xyz)
    assert [p[0] for p in cut] == [a]
    assert len(m.points_of(b)) == 600


def test_the_short_stub_between_a_valve_and_the_run_end_is_cut_off_but_not_one_beyond_a_tee():
    from asbuilt.orchestrator.lifting import split_pipes_at_junctions

    rng = np.random.default_rng(9)
    run = _tube(rng, [0, 0, 2.5], [0.4, 0, 2.5], 0.03, 7)
    main = _tube(rng, [0.6, 0, 2.5], [3.0, 0, 2.5], 0.03, 200)
    valve = rng.normal([0.5, 0, 2.53], [0.03, 0.03, 0.03], (20, 3))
    xyz = np.vstack([run, main, valve])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, 207), _ev(0, 0, "pipe"))
    m.add_observation(np.arange(207, 227), _ev(0, 1, "valve"))
    cut = split_pipes_at_junctions(m, xyz)
    assert len(cut) == 1 and cut[0][0] == a and set(m.points_of(cut[0][1])) == set(range(7))
    riser = _tube(rng, [0.5, 0, 2.53], [0.5, 0, 3.0], 0.02, 40)
    tee = np.vstack([run, main, riser])
    t = InstanceMap(len(tee))
    t.add_observation(np.arange(0, 207), _ev(0, 0, "pipe"))
    t.add_observation(np.arange(207, 247), _ev(0, 1, "pipe"))
    assert split_pipes_at_junctions(t, tee) == [], "beyond a tee a piece needs 10 points"


def test_a_branch_is_cut_at_a_drop_kept_from_a_few_points_but_not_at_a_sliver():
    from asbuilt.orchestrator.lifting import split_pipes_at_junctions

    rng = np.random.default_rng(6)
    branch = _tube(rng, [0, 0, 2.45], [4, 0, 2.45], 0.025, 400)
    drop = np.column_stack([np.full(7, 2.0), np.zeros(7), np.linspace(2.40, 2.22, 7)]) + rng.normal(0, 0.003, (7, 3))
    sliver = np.array([[3.0, 0.0, 2.40], [3.0, 0.0, 2.37], [3.0, 0.0, 2.34]])
    xyz = np.vstack([branch, drop, sliver])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, 400), _ev(0, 0, "pipe"))
    m.add_observation(np.arange(400, 407), _ev(0, 1, "pipe"))
    m.add_observation(np.arange(407, 410), _ev(0, 2, "pipe"))
    cut = split_pipes_at_junctions(m, xyz)
    assert len(cut) == 1 and cut[0][0] == a
    xa, xn = xyz[m.points_of(a), 0], xyz[m.points_of(cut[0][1]), 0]
    assert min(xa.max(), xn.max()) <= 2.0 + 1e-9 <= max(xa.min(), xn.min()) + 2e-9

def test_a_run_found_to_branch_once_is_cut_there_again_and_not_joined_across_it():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments, split_pipes_at_junctions

    rng = np.random.default_rng(9)
    run = _tube(rng, [0, 0, 2.45], [4, 0, 2.45], 0.025, 400)
    m = InstanceMap(len(run))
    a, _ = m.add_observation(np.arange(400), _ev(0, 0, "pipe"))
    assert split_pipes_at_junctions(m, run) == []
    cut = split_pipes_at_junctions(m, run, known_joints=[[2.0, 0.0, 2.45]])
    assert [p[0] for p in cut] == [a]
    x = run[m.points_of(cut[0][1]), 0]
    assert x.min() >= 2.0 - 1e-9 or x.max() <= 2.0 + 1e-9
    assert merge_coplanar_fragments(m, run, known_joints=[[2.0, 0.0, 2.45]]) == []
    assert len(merge_coplanar_fragments(m, run)) == 1, "without the joint the two pieces are one pipe seen twice"
    assert len(m.instances) == 1


def test_unsure_close_ups_do_not_flip_a_label_a_clear_view_gave():
    m = InstanceMap(50)
    a, _ = m.add_observation(np.arange(0, 40), _ev(0, 0, "light", prob=0.95, score=0.9))
    for v in (1, 2, 3):
        m.add_observation(np.arange(0, 40), _ev(v, 0, "vent", prob=0.6, score=0.85))
    assert m.instances[a].label == "light"
    u = InstanceMap(50)
    b, _ = u.add_observation(np.arange(0, 40), _ev(0, 0, "light", prob=0.7, score=0.9))
    for v in (1, 2, 3):
        u.add_observation(np.arange(0, 40), _ev(v, 0, "vent", prob=0.6, score=0.85))
    assert u.instances[b].label == "vent"


def test_pieces_cut_apart_and_joined_again_count_each_observation_once():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments
    from asbuilt.orchestrator.recut import recut_instances

    xyz = np.array([[x, 0.0, z] for x in np.arange(0.0, 2.0, 0.05) for z in np.arange(0.0, 1.0, 0.05)])
    n = len(xyz)
    m = InstanceMap(n)
    a, _ = m.add_observation(np.arange(n), _ev(0, 0, "wall", prob=0.97, score=0.8))
    m.add_observation(np.arange(0, 20), _ev(1, 3, "wall", prob=0.6, score=0.9))
    votes = m.instances[a].label_votes()
    left = np.flatnonzero(xyz[:, 0] < 1.0)
    for _ in range(5):
        recut_instances(m, sorted(m.instances), np.arange(n), [left, np.setdiff1d(np.arange(n), left)], xyz,
                        attach_m=0.1)
        assert len(m.instances) == 2
        merge_coplanar_fragments(m, xyz, labels=("wall",))
        assert len(m.instances) == 1
    inst = next(iter(m.instances.values()))
    assert len(inst.evidence) == 2 and inst.label_votes() == votes, "copies carried by the cuts count once"
    inst.add_evidence([_ev(1, 3, "wall", prob=0.6, score=0.9), _ev(2, 0, "pipe", prob=0.95, score=0.9)])
    assert len(inst.evidence) == 3


def test_touching_parts_of_one_basin_join_but_neighbouring_basins_stay_apart():
    from asbuilt.orchestrator.lifting import merge_compact_fragments

    rng = np.random.default_rng(2)

    def box(lo, hi, n):
        return rng.uniform(lo, hi, (n, 3))

    left = box([0.0, 0.0, 0.8], [0.25, 0.4, 0.9], 200)
    right = box([0.26, 0.0, 0.8], [0.5, 0.4, 0.9], 200)
    other = box([1.0, 0.0, 0.8], [1.5, 0.4, 0.9], 300)
    xyz = np.vstack([left, right, other])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(0, 200), _ev(0, 0, "basin"))
    b, _ = m.add_observation(np.arange(200, 400), _ev(1, 0, "basin"))
    c, _ = m.add_observation(np.arange(400, 700), _ev(1, 1, "basin"))
    pairs = merge_compact_fragments(m, xyz)
    assert [set(p) for p in pairs] == [{a, b}]
    assert c in m.instances and len(m.instances) == 2


def test_a_basin_rim_and_bowl_seen_apart_join_but_two_lights_that_far_apart_stay_two():
    from asbuilt.orchestrator.lifting import merge_compact_fragments

    rng = np.random.default_rng(3)
    rim = rng.uniform([0.0, 0.3, 0.85], [0.5, 0.45, 0.88], (120, 3))
    bowl = rng.uniform([0.1, 0.05, 0.72], [0.4, 0.25, 0.78], (80, 3))
    neighbour = rng.uniform([0.85, 0.0, 0.7], [1.35, 0.45, 0.88], (150, 3))
    lamp_a = rng.uniform([0.0, 3.0, 2.99], [0.3, 3.3, 3.0], (60, 3))
    lamp_b = rng.uniform([0.4, 3.0, 2.99], [0.7, 3.3, 3.0], (60, 3))
    xyz = np.vstack([rim, bowl, neighbour, lamp_a, lamp_b])
    m = InstanceMap(len(xyz))
    r, _ = m.add_observation(np.arange(0, 120), _ev(0, 0, "basin"))
    b, _ = m.add_observation(np.arange(120, 200), _ev(1, 0, "basin"))
    n, _ = m.add_observation(np.arange(200, 350), _ev(1, 1, "basin"))
    la, _ = m.add_observation(np.arange(350, 410), _ev(0, 1, "light"))
    lb, _ = m.add_observation(np.arange(410, 470), _ev(0, 2, "light"))
    assert merge_compact_fragments(m, xyz) == [(r, b)], "10 cm apart: one basin; lights join only when touching"
    assert {n, la, lb} <= set(m.instances)


def test_a_urinal_rim_named_a_basin_joins_the_urinal_but_a_basin_beside_it_stays():
    from asbuilt.orchestrator.lifting import join_sanitary_pieces

    rng = np.random.default_rng(8)
    urinal = rng.uniform([0.0, 0.0, 0.4], [0.4, 0.35, 1.0], (150, 3))
    rim = rng.uniform([0.0, 0.3, 0.95], [0.4, 0.4, 1.0], (25, 3))
    basin = rng.uniform([1.0, 0.0, 0.8], [1.5, 0.45, 0.9], (150, 3))
    big = rng.uniform([0.42, 0.0, 0.4], [0.7, 0.35, 0.9], (80, 3))
    xyz = np.vstack([urinal, rim, basin, big])
    m = InstanceMap(len(xyz))
    u, _ = m.add_observation(np.arange(0, 150), _ev(0, 0, "urinal"))
    r, _ = m.add_observation(np.arange(150, 175), _ev(0, 1, "basin"))
    b, _ = m.add_observation(np.arange(175, 325), _ev(0, 2, "basin"))
    g, _ = m.add_observation(np.arange(325, 405), _ev(0, 3, "basin"))
    assert join_sanitary_pieces(m, xyz) == [(u, r)]
    assert m.instances[u].label == "urinal" and len(m.points_of(u)) == 175
    assert {b, g} <= set(m.instances), "a basin beside it and a piece over a third of its size stay"


def test_a_run_end_cut_off_short_of_the_tee_at_its_far_end_joins_the_run_again():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    rng = np.random.default_rng(10)
    run = _tube(rng, [0, 0, 2.45], [4, 0, 2.45], 0.025, 1600)
    for cut_at, tee_at, joined in ((0.14, 0.02, 1), (2.0, 2.05, 0)):
        m = InstanceMap(len(run))
        m.add_observation(np.nonzero(run[:, 0] >= cut_at)[0], _ev(0, 0, "pipe"))
        m.add_observation(np.nonzero(run[:, 0] < cut_at)[0], _ev(0, 1, "pipe"))
        got = merge_coplanar_fragments(m, run, known_joints=[[tee_at, 0.0, 2.45]])
        assert len(got) == joined, "a tee at the far end of the short piece parts nothing; one at the gap does"


def _column(rng, x, y, n, z0=0.15, z1=1.95, noise=0.003):
    """A vertical line of scan points at (x, y): a plate's edge seen end-on."""
    return np.column_stack([np.full(n, x), np.full(n, y), np.linspace(z0, z1, n)]) + rng.normal(0, noise, (n, 3))


def test_edge_columns_of_one_plate_join_each_other_and_a_small_plate_in_line_but_not_a_plate_across():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    rng = np.random.default_rng(11)
    edge = [_column(rng, 1.735, 1.5, 60), _column(rng, 1.755, 1.5, 60)]
    front = np.array([[x, 1.6, z] for x in np.arange(0.3, 1.7, 0.04) for z in np.arange(0.15, 1.95, 0.04)])
    stub = np.array([[1.745, y, z] for y in np.arange(1.27, 1.45, 0.04) for z in np.arange(0.15, 1.95, 0.04)])
    far = _column(rng, 1.745, 1.9, 60)
    for parts, joined in (([edge[0], edge[1], front, far], (0, 1)), ([stub, edge[0], edge[1], front], (0, 1, 2))):
        xyz = np.vstack(parts)
        m = InstanceMap(len(xyz))
        start = 0
        for k, p in enumerate(parts):
            m.add_observation(np.arange(start, start + len(p)), _ev(0, k, "partition", n=len(p)))
            start += len(p)
        merge_coplanar_fragments(m, xyz)
        owner = m.owner[np.cumsum([0] + [len(p) for p in parts[:-1]])]
        assert len({int(owner[k]) for k in joined}) == 1, "a plate's edge columns and the plate they end join"
        assert all(owner[k] != owner[joined[0]] for k in range(len(parts)) if k not in joined), (
            "the front across the joint and a column 0.4 m beyond the plate's end are other plates")


def test_two_pieces_of_a_branch_are_not_joined_across_a_drop_whose_axis_is_too_short_to_fit():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    rng = np.random.default_rng(12)
    left = _tube(rng, [0, 0, 2.45], [1.9, 0, 2.45], 0.02, 200)
    right = _tube(rng, [2.1, 0, 2.45], [4, 0, 2.45], 0.02, 200)
    drop = np.column_stack([rng.uniform(1.93, 2.05, 9), rng.normal(0, 0.01, 9), np.linspace(2.42, 2.3, 9)])
    xyz = np.vstack([left, right, drop])
    m = InstanceMap(len(xyz))
    a, _ = m.add_observation(np.arange(200), _ev(0, 0, "pipe"))
    b, _ = m.add_observation(np.arange(200, 400), _ev(0, 1, "pipe"))
    c, _ = m.add_observation(np.arange(400, 409), _ev(0, 2, "pipe"))
    assert merge_coplanar_fragments(m, xyz) == [], "the drop's ends make no joint: its axis leans along the run"
    assert {a, b, c} <= set(m.instances)
    m.instances[c].evidence[0].label = "wall"
    assert len(merge_coplanar_fragments(m, xyz)) == 1, "without the drop the two pieces are one pipe seen twice"


def test_a_pipe_crossing_a_hands_width_under_the_stretch_between_two_pieces_makes_no_joint_there():
    from asbuilt.orchestrator.lifting import merge_coplanar_fragments

    rng = np.random.default_rng(13)
    left = _tube(rng, [0, 0, 2.45], [1.9, 0, 2.45], 0.02, 200)
    right = _tube(rng, [2.1, 0, 2.45], [4, 0, 2.45], 0.02, 200)
    crossing = _tube(rng, [2.0, -1.0, 2.32], [2.0, 1.0, 2.32], 0.02, 400)
    xyz = np.vstack([left, right, crossing])
    m = InstanceMap(len(xyz))
    m.add_observation(np.arange(200), _ev(0, 0, "pipe"))
    m.add_observation(np.arange(200, 400), _ev(0, 1, "pipe"))
    m.add_observation(np.arange(400, 800), _ev(0, 2, "pipe"))
    assert len(merge_coplanar_fragments(m, xyz)) == 1
