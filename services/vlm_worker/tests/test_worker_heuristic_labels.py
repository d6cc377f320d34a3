"""Heuristic labelling on features that segment_features computes from constructed point sets of site elements."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.errors import InputError
from asbuilt.core.features import segment_features
from asbuilt.core.messages.vlm import DEFAULT_VOCABULARY, LabelMasksTask, check_answer
from asbuilt.vlm_worker.heuristic import MODEL, HeuristicBackend
from asbuilt.vlm_worker.rules_labels import category_scores

FLOOR, CEILING = 0.0, 3.0
WALLS = [[0.0, 1.0, 0.0, -2.0], [1.0, 0.0, 0.0, -4.0]]
"""Walls y = 2 m and x = 4 m (planes n·x + d = 0)."""
PIPE = {"start": [0.0, 0.0, 2.6], "end": [3.0, 0.0, 2.6], "radius": 0.025}


def plane(rng, centre, u, v, su, sv, n=1500, noise=0.002):
    """Points on a su x sv metre rectangle spanned by unit vectors u, v around centre."""
    c, u, v = (np.asarray(x, float) for x in (centre, u, v))
    a, b = rng.uniform(-su / 2, su / 2, n), rng.uniform(-sv / 2, sv / 2, n)
    return c + a[:, None] * u + b[:, None] * v + rng.normal(0, noise, n)[:, None] * np.cross(u, v)


def cylinder(rng, start, end, r, n=1500, arc=np.pi, noise=0.0005):
    """Points on the visible arc of a cylinder surface from start to end, radius r metres."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    d = (b - a) / np.linalg.norm(b - a)
    t = np.cross(d, [0, 0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0, 0])
    t /= np.linalg.norm(t)
    s = np.cross(d, t)
    h, th = rng.uniform(0, np.linalg.norm(b - a), n), rng.uniform(0, arc, n)
    rr = r + rng.normal(0, noise, n)
    return a + h[:, None] * d + rr[:, None] * (np.cos(th)[:, None] * t + np.sin(th)[:, None] * s)


def ellipsoid(rng, centre, radii, n=1500, lower_half=False):
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    if lower_half:
        p[:, 2] = -np.abs(p[:, 2])
    return np.asarray(centre) + p * np.asarray(radii)


def colour(n, rgb):
    return np.tile(np.asarray(rgb, np.uint8), (n, 1))


GREY, WHITE, LAMP = (128, 128, 132), (238, 238, 232), (252, 252, 246)
"""Painted grey, porcelain white, and a lit diffuser (near the sensor's white point)."""


def scene(rng):
    """name -> (points, colours, expected label, extra segment_features kwargs)."""
    return {
        "door": (plane(rng, [1.0, 2.0, 1.05], [1, 0, 0], [0, 0, 1], 0.9, 2.1), GREY, "door", {}),
        "window": (plane(rng, [4.1, 0.5, 1.5], [0, 1, 0], [0, 0, 1], 1.2, 1.0), GREY, "window", {}),
        "wall": (plane(rng, [0.0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 4.0, 3.0), GREY, "wall", {}),
        "floor": (plane(rng, [1.5, 0.0, 0.0], [1, 0, 0], [0, 1, 0], 3.0, 3.0), GREY, "floor", {}),
        "ceiling": (plane(rng, [1.5, 0.0, 3.0], [1, 0, 0], [0, 1, 0], 3.0, 3.0), GREY, "ceiling", {}),
        "light": (plane(rng, [1.0, 1.0, 2.99], [1, 0, 0], [0, 1, 0], 0.6, 0.6), LAMP, "light", {}),
        "vent": (plane(rng, [2.0, -1.0, 2.99], [1, 0, 0], [0, 1, 0], 0.4, 0.4), (90, 90, 95), "vent", {}),
        "partition": (plane(rng, [2.0, 0.5, 1.05], [0, 1, 0], [0, 0, 1], 1.5, 1.8), GREY, "partition", {}),
        "pipe": (cylinder(rng, [0.0, 0.0, 2.6], [3.0, 0.0, 2.6], 0.025), GREY, "pipe", {}),
        "valve": (cylinder(rng, [1.0, 0.0, 2.6], [1.12, 0.0, 2.6], 0.06, arc=2 * np.pi), (180, 30, 30), "valve", {"pipes": [PIPE]}),
        "sprinkler": (cylinder(rng, [3.0, 0.0, 2.57], [3.0, 0.0, 2.52], 0.022, arc=2 * np.pi), (200, 60, 40), "sprinkler", {"pipes": [PIPE]}),
        "basin": (ellipsoid(rng, [3.78, 0.0, 0.86], [0.22, 0.27, 0.1], lower_half=True), WHITE, "basin", {}),
        "urinal": (ellipsoid(rng, [3.85, -1.0, 0.9], [0.16, 0.19, 0.33]), WHITE, "urinal", {}),
    }


def _features(pts, rgb, **kw):
    return segment_features(pts, colour(len(pts), rgb), floor_z=FLOOR, ceiling_z=CEILING, walls=WALLS, **kw)


@pytest.fixture(scope="module")
def backend():
    return HeuristicBackend(embeddings="off")


@pytest.mark.parametrize("seed", [3, 11, 29])
def test_clear_site_elements_get_their_label_above_the_agent_threshold(backend, seed):
    items = scene(np.random.default_rng(seed))
    features = {i: _features(p, rgb, **kw) for i, (p, rgb, _, kw) in enumerate(items.values())}
    task = LabelMasksTask(image=np.zeros((4, 4, 3), np.uint8), mask_ids=list(features), vocabulary=list(DEFAULT_VOCABULARY), features=features)
    answer = backend.answer(task)
    check_answer(task, answer)
    got = {lab.mask_id: (lab.label, lab.probability) for lab in answer.labels}
    for i, (name, (_, _, expected, _)) in enumerate(items.items()):
        assert got[i][0] == expected, f"{name}: {got[i]}"
        assert got[i][1] >= 0.9, f"{name}: {got[i]}"
    assert answer.model == MODEL


def test_geometry_keys_describe_the_shapes():
    rng = np.random.default_rng(4)
    door = _features(plane(rng, [1.0, 2.0, 1.05], [1, 0, 0], [0, 0, 1], 0.9, 2.1), GREY)
    assert door["orientation"] == "vertical" and door["touches_floor"] and not door["touches_ceiling"]
    assert door["on_wall_plane"] and door["wall_distance_m"] < 0.01
    assert door["extent"][0] == pytest.approx(2.1, abs=0.08) and door["extent"][1] == pytest.approx(0.9, abs=0.05)
    assert door["planarity"] > 0.9 and door["cylindricity"] < 0.3
    pipe = _features(cylinder(rng, [0.0, 0.0, 2.6], [3.0, 0.0, 2.6], 0.025), GREY)
    assert pipe["cylinder_radius_m"] == pytest.approx(0.025, abs=0.003) and pipe["cylindricity"] > 0.8
    assert pipe["axis_orientation"] == "horizontal" and abs(pipe["axis"][0]) > 0.99
    light = _features(plane(rng, [1.0, 1.0, 2.99], [1, 0, 0], [0, 1, 0], 0.6, 0.6), WHITE)
    assert light["orientation"] == "horizontal" and light["touches_ceiling"] and light["color_hsv"][2] > 0.9
    assert door["wall_angle_deg"] < 5
    screen = _features(plane(rng, [1.0, 2.0 - 0.3, 0.9], [0, 1, 0], [0, 0, 1], 0.45, 0.9), GREY)
    assert screen["wall_angle_deg"] > 85
    thin = {"start": [0.0, 0.0, 2.6], "end": [3.0, 0.0, 2.6], "radius": 0.02}
    thick = {"start": [0.0, 1.0, 2.6], "end": [3.0, 1.0, 2.6], "radius": 0.06}
    lump = _features(ellipsoid(rng, [1.0, 0.05, 2.6], [0.1, 0.06, 0.06]), GREY, pipes=[thick, thin])
    assert lump["touches_pipe"] and lump["pipe_radius_m"] == 0.02
    assert screen["plane_inlier_fraction"] > 0.95 and screen["inlier_planarity"] > 0.9
    assert pipe["inlier_planarity"] < 0.6, "the band of a pipe around its best plane is no plate"


def test_ambiguous_plate_stays_below_the_threshold(backend):
    rng = np.random.default_rng(5)
    plate = _features(plane(rng, [2.0, 0.5, 0.97], [0, 1, 0], [0, 0, 1], 0.9, 1.94), GREY)
    task = LabelMasksTask(image=np.zeros((4, 4, 3), np.uint8), mask_ids=[7], vocabulary=list(DEFAULT_VOCABULARY), features={7: plate})
    lab = backend.answer(task).labels[0]
    assert lab.label in ("door", "partition") and lab.probability < 0.9


def test_labels_are_restricted_to_the_task_vocabulary(backend):
    rng = np.random.default_rng(6)
    pts = cylinder(rng, [0.0, 0.0, 2.6], [3.0, 0.0, 2.6], 0.025)
    f = {1: _features(pts, GREY)}
    img = np.zeros((4, 4, 3), np.uint8)
    only_doors = backend.answer(LabelMasksTask(image=img, mask_ids=[1], vocabulary=["door", "window"], features=f)).labels[0]
    assert only_doors.label == "unknown" and only_doors.probability < 0.9
    synonym = backend.answer(LabelMasksTask(image=img, mask_ids=[1], vocabulary=["Water Pipe", "wall"], features=f)).labels[0]
    assert synonym.label == "water pipe" and synonym.probability >= 0.9
    nothing = backend.answer(LabelMasksTask(image=img, mask_ids=[1, 2], vocabulary=["pipe"], features=f)).labels
    assert nothing[1].label == "unknown" and nothing[1].probability == 0.0


def test_bad_point_sets_are_input_errors():
    with pytest.raises(InputError, match=r"\(M, 3\)"):
        segment_features(np.zeros((5, 2)), None, floor_z=0, ceiling_z=3)
    with pytest.raises(InputError, match="at least 3"):
        segment_features(np.full((5, 3), np.nan), None, floor_z=0, ceiling_z=3)
    with pytest.raises(InputError, match="floor_z < ceiling_z"):
        segment_features(np.random.default_rng(0).normal(size=(9, 3)), None, floor_z=3, ceiling_z=0)
    with pytest.raises(InputError, match="walls"):
        segment_features(np.random.default_rng(0).normal(size=(9, 3)), None, floor_z=0, ceiling_z=3, walls=[[0, 0, 0, 1]])


def _label(backend, f):
    task = LabelMasksTask(image=np.zeros((4, 4, 3), np.uint8), mask_ids=[1], vocabulary=list(DEFAULT_VOCABULARY), features={1: f})
    lab = backend.answer(task).labels[0]
    return lab.label, lab.probability


def _confident(backend, f, label, p_min=0.9):
    """Whether the backend names the segment `label` with probability at least p_min."""
    got, p = _label(backend, f)
    return got == label and p >= p_min


def hung_pipe(rng, x0, x1, y, z, r, rods_to_z, n=1200):
    """A pipe along x at (y, z) with vertical hanger rods (5 mm) up to height rods_to_z every 0.6 m."""
    pts = [cylinder(rng, [x0, y, z], [x1, y, z], r, n=n)]
    for x in np.arange(x0 + 0.3, x1, 0.6):
        pts.append(cylinder(rng, [x, y, z + r], [x, y, rods_to_z], 0.005, n=80, arc=2 * np.pi))
    return np.concatenate(pts)


def test_robust_section_finds_the_pipe_radius_despite_hangers(backend):
    rng = np.random.default_rng(8)
    f = _features(hung_pipe(rng, 0.0, 2.4, 0.5, 2.55, 0.04, CEILING), GREY)
    assert f["section_radius_m"] == pytest.approx(0.04, abs=0.006)
    assert f["section_inlier_fraction"] > 0.65 and f["section_arc_deg"] > 120
    assert _label(backend, f)[0] == "pipe"
    strip = _features(plane(rng, [1.0, 2.0, 1.05], [1, 0, 0], [0, 0, 1], 0.06, 2.1, n=400), GREY)
    assert strip["section_arc_deg"] < 60 or strip["section_inlier_fraction"] < 0.4


def test_glazing_set_back_into_the_wall_is_a_window(backend):
    rng = np.random.default_rng(9)
    pane = plane(rng, [4.15, 0.5, 1.5], [0, 1, 0], [0, 0, 1], 1.2, 1.0)
    label, p = _label(backend, _features(pane, (128, 158, 178)))
    assert label == "window" and p >= 0.9
    far = plane(rng, [4.6, 0.5, 1.5], [0, 1, 0], [0, 0, 1], 1.2, 1.0)
    assert _label(backend, _features(far, (128, 158, 178)))[0] != "window"
    flush = _features(plane(rng, [4.0, 0.5, 1.5], [0, 1, 0], [0, 0, 1], 1.2, 1.0), (128, 158, 178))
    assert flush["on_wall_plane"] and _label(backend, flush)[0] != "window", "a patch of the wall face is no glazing"


def test_a_pane_in_its_frame_with_a_sill_proud_of_the_wall_is_a_window_though_less_planar_than_a_leaf(backend):
    rng = np.random.default_rng(19)
    pane = plane(rng, [4.12, 0.5, 1.5], [0, 1, 0], [0, 0, 1], 1.1, 0.9, n=400)
    frame = [plane(rng, [4.15, 0.5, z], [0, 1, 0], [0, 0, 1], 1.2, 0.05, n=60) for z in (1.03, 1.97)]
    sill = [plane(rng, [3.94, 0.5, z], [0, 1, 0], [0, 0, 1], 1.3, 0.04, n=50) for z in (0.98, 1.02)]
    f = _features(np.vstack([pane, *frame, *sill]), (128, 158, 178))
    assert 0.5 < f["planarity"] < 0.85 and f["wall_setback_m"] > 0.05
    label, p = _label(backend, f)
    assert label == "window" and p >= 0.9
    leaf = np.vstack([plane(rng, [4.12, 0.5, 1.05], [0, 1, 0], [0, 0, 1], 0.9, 2.1, n=500), *sill])
    assert _label(backend, _features(leaf, (128, 158, 178)))[0] != "window", "a leaf to the floor is no window"


def test_raised_plate_on_a_wall_line_is_a_partition_and_a_floor_to_ceiling_plate_a_wall(backend):
    rng = np.random.default_rng(10)
    plate = plane(rng, [1.0, 2.0, 0.18 + 0.95], [1, 0, 0], [0, 0, 1], 1.5, 1.9)
    label, p = _label(backend, _features(plate, (60, 80, 150)))
    assert label == "partition" and p >= 0.9
    full = plane(rng, [1.0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 1.5, 3.0)
    assert _label(backend, _features(full, (60, 80, 150)))[0] == "wall"


def test_only_a_panel_sized_bright_patch_on_the_ceiling_is_a_light(backend):
    rng = np.random.default_rng(12)
    lamp = _features(plane(rng, [1.0, 1.0, 2.97], [1, 0, 0], [0, 1, 0], 1.2, 0.3), LAMP)
    assert _confident(backend, lamp, "light")
    strip = _features(plane(rng, [1.0, 1.0, 2.99], [1, 0, 0], [0, 1, 0], 0.8, 0.06), LAMP)
    assert _label(backend, strip)[0] == "ceiling"
    bright_field = _features(plane(rng, [1.5, 1.0, 2.99], [1, 0, 0], [0, 1, 0], 2.0, 0.9), LAMP)
    assert _label(backend, bright_field)[0] == "ceiling"


def test_raised_urinal_screen_across_a_wall_is_a_partition(backend):
    rng = np.random.default_rng(13)
    screen = plane(rng, [1.0, 2.0 - 0.225, 0.9], [0, 1, 0], [0, 0, 1], 0.45, 0.9)
    assert _label(backend, _features(screen, (200, 200, 205)))[0] == "partition"


def test_slender_strip_hugging_a_wall_below_the_service_zone_is_not_a_confident_pipe(backend):
    rng = np.random.default_rng(14)
    riser = cylinder(rng, [1.0, 2.0 - 0.03, 0.3], [1.0, 2.0 - 0.03, 1.6], 0.03)
    label, p = _label(backend, _features(riser, GREY))
    assert label in ("pipe", "unknown") and p < 0.9
    service = _features(cylinder(rng, [0.0, 1.0, 2.6], [3.0, 1.0, 2.6], 0.03), GREY)
    assert _confident(backend, service, "pipe")


def test_door_frame_strip_and_lower_leaf_are_doors_below_the_confident_level(backend):
    rng = np.random.default_rng(15)
    face = plane(rng, [1.0, 2.0 - 0.015, 1.08], [1, 0, 0], [0, 0, 1], 0.06, 2.16, n=500)
    edge = plane(rng, [1.03, 2.0 - 0.0075, 1.08], [0, 1, 0], [0, 0, 1], 0.015, 2.16, n=150)
    label, p = _label(backend, _features(np.concatenate([face, edge]), (77, 77, 82)))
    assert label == "door" and p < 0.9
    lower_leaf = plane(rng, [1.0, 2.07, 0.6], [1, 0, 0], [0, 0, 1], 0.9, 1.2)
    label, p = _label(backend, _features(lower_leaf, (150, 110, 70)))
    assert label == "door" and p < 0.9


def test_a_run_of_parallel_pipes_under_the_ceiling_is_pipework_but_a_ceiling_strip_is_not(backend):
    rng = np.random.default_rng(16)
    run = np.concatenate([hung_pipe(rng, 0.0, 2.0, 0.5, 2.7, 0.03, CEILING), hung_pipe(rng, 0.0, 2.0, 0.75, 2.75, 0.02, CEILING)])
    label, p = _label(backend, _features(run, GREY))
    assert label == "pipe"
    strip = _features(plane(rng, [1.0, 0.6, 2.995], [1, 0, 0], [0, 1, 0], 2.0, 0.3), GREY)
    assert _label(backend, strip)[0] != "pipe"


def test_thin_pipe_seen_from_below_through_range_noise_is_a_pipe_but_a_ceiling_edge_strip_is_not(backend):
    rng = np.random.default_rng(17)
    underside = cylinder(rng, [0.0, 0.5, 2.93], [2.2, 0.5, 2.93], 0.018, n=120, noise=0.005)
    underside[:, 2] = 2.93 - np.abs(underside[:, 2] - 2.93)
    f = _features(underside, GREY)
    assert f["linearity"] > 0.95 and _confident(backend, f, "pipe")
    strip = _features(plane(rng, [1.1, 0.5, 2.998], [1, 0, 0], [0, 1, 0], 2.2, 0.03, n=120), GREY)
    assert _label(backend, strip)[0] != "pipe"


def test_a_short_drop_to_its_head_is_no_sprinkler_and_a_bulky_inline_body_is_a_valve(backend):
    rng = np.random.default_rng(18)
    drop = _features(cylinder(rng, [1.5, 0.0, 2.575], [1.5, 0.0, 2.445], 0.016, n=60, arc=2 * np.pi), GREY, pipes=[PIPE])
    assert _label(backend, drop)[0] != "sprinkler"
    ends = [{"start": [0.0, 0.0, 2.6], "end": [0.9, 0.0, 2.6], "radius": 0.04},
            {"start": [1.2, 0.0, 2.6], "end": [3.0, 0.0, 2.6], "radius": 0.04}]
    body = np.concatenate([ellipsoid(rng, [1.05, 0.0, 2.6], [0.15, 0.08, 0.08], n=300),
                           cylinder(rng, [1.05, 0.0, 2.68], [1.05, 0.0, 2.8], 0.01, n=40, arc=2 * np.pi)])
    assert _confident(backend, _features(body, (180, 30, 30), pipes=ends), "valve")
    stub = _features(cylinder(rng, [1.2, 0.0, 2.6], [1.55, 0.0, 2.6], 0.04, n=200), GREY, pipes=ends)
    assert _label(backend, stub)[0] != "valve"
    clamp = _features(cylinder(rng, [2.0, 0.0, 2.6], [2.03, 0.0, 2.6], 0.045, n=80, arc=2 * np.pi), (90, 90, 92), pipes=ends)
    assert _label(backend, clamp)[0] != "valve"
    along_wall = [{"start": [0.0, 1.9, 1.6], "end": [3.0, 1.9, 1.6], "radius": 0.02}]
    wall_patch = _features(ellipsoid(rng, [1.05, 1.96, 1.6], [0.15, 0.05, 0.1], n=300), (180, 30, 30), pipes=along_wall)
    assert wall_patch["wall_distance_m"] < 0.01 and _label(backend, wall_patch)[0] != "valve"



def test_a_thinly_scanned_drop_under_its_pipe_is_a_pipe_but_a_hanger_up_to_the_ceiling_and_a_head_are_not(backend):
    for seed in range(5):
        rng = np.random.default_rng(100 + seed)
        drop = cylinder(rng, [1.5, 0.0, 2.575], [1.5, 0.0, 2.44], 0.016, n=10, noise=0.005)
        assert _confident(backend, _features(drop, GREY, pipes=[PIPE]), "pipe"), seed
        assert not _confident(backend, _features(drop, GREY), "pipe"), "no known pipe above it: no drop"
    hanger = cylinder(rng, [1.0, 0.0, 2.625], [1.0, 0.0, 2.99], 0.005, n=12, noise=0.005)
    assert not _confident(backend, _features(hanger, GREY, pipes=[PIPE]), "pipe")
    head = ellipsoid(rng, [1.5, 0.0, 2.41], [0.03, 0.03, 0.025], n=14, lower_half=True)
    assert _label(backend, _features(head, (200, 40, 40), pipes=[PIPE]))[0] != "pipe"


def test_a_screen_masked_with_a_piece_of_the_urinal_beside_it_is_still_a_partition(backend):
    rng = np.random.default_rng(25)
    screen = plane(rng, [1.0, 2.0 - 0.225, 0.9], [0, 1, 0], [0, 0, 1], 0.45, 0.9, n=300)
    bowl = ellipsoid(rng, [1.25, 1.85, 0.75], [0.15, 0.15, 0.25], n=100)
    f = _features(np.concatenate([screen, bowl]), WHITE)
    assert f["planarity"] < 0.6 and f["plane_inlier_fraction"] > 0.7
    assert _label(backend, f)[0] == "partition"


def test_the_front_rim_of_a_basin_is_the_basin_not_a_pipe(backend):
    rng = np.random.default_rng(19)
    rim = cylinder(rng, [0.65, 1.57, 0.8], [1.35, 1.57, 0.8], 0.045, n=300, arc=2 * np.pi, noise=0.002)
    label, p = _label(backend, _features(rim, WHITE))
    assert label == "basin" and p > 0.6
    assert _label(backend, _features(rim, GREY))[0] == "pipe"


def test_a_white_wall_patch_with_a_pipe_in_front_is_no_urinal_bowl(backend):
    rng = np.random.default_rng(20)
    patch = np.concatenate([plane(rng, [1.5, 2.0, 0.65], [1, 0, 0], [0, 0, 1], 0.9, 0.8, n=300),
                            cylinder(rng, [1.05, 1.93, 0.3], [1.95, 1.93, 0.3], 0.02, n=120)])
    assert _label(backend, _features(patch, WHITE))[0] != "urinal"


def test_a_raised_front_seen_whole_a_screen_across_its_wall_and_a_panel_edge_on_are_partition_evidence(backend):
    rng = np.random.default_rng(21)
    front = _features(plane(rng, [1.0, 1.2, 0.18 + 0.935], [1, 0, 0], [0, 0, 1], 0.9, 1.87), (60, 80, 150))
    assert _confident(backend, front, "partition")
    screen = _features(plane(rng, [1.0, 2.0 - 0.1 - 0.225, 0.9], [0, 1, 0], [0, 0, 1], 0.45, 0.9), (200, 200, 205))
    assert not screen["touches_wall"] and _label(backend, screen)[0] == "partition"
    edge = _features(plane(rng, [2.5, 1.0, 0.2 + 0.9], [0, 1, 0], [0, 0, 1], 0.02, 1.8, n=200), (60, 80, 150))
    assert _label(backend, edge)[0] != "pipe"


def test_a_basin_as_tall_as_it_is_wide_is_a_basin_and_urinals_taller_than_wide_stay_urinals(backend):
    rng = np.random.default_rng(31)
    basin = ellipsoid(rng, [1.2, 1.75, 0.69], [0.27, 0.25, 0.25], n=300)
    label, p = _label(backend, _features(basin, WHITE))
    assert label == "basin" and p >= 0.9
    wall_hung = ellipsoid(rng, [2.2, 1.8, 0.75], [0.19, 0.16, 0.33], n=300)
    standing = ellipsoid(rng, [3.0, 1.8, 0.53], [0.19, 0.18, 0.52], n=300)
    for urinal in (wall_hung, standing):
        label, p = _label(backend, _features(urinal, WHITE))
        assert label == "urinal" and p >= 0.9


def test_a_tee_of_thin_pipes_seen_together_lies_flat_and_is_no_valve(backend):
    rng = np.random.default_rng(32)
    run = [{"start": [0.0, 0.0, 2.6], "end": [3.0, 0.0, 2.6], "radius": 0.016}]
    tee = np.concatenate([cylinder(rng, [1.3, 0.0, 2.6], [1.75, 0.0, 2.6], 0.016, n=120),
                          cylinder(rng, [1.5, 0.0, 2.6], [1.5, 0.21, 2.6], 0.016, n=60)])
    f = _features(tee, (200, 120, 90), pipes=run)
    assert f["extent"][2] < 0.15 * f["extent"][0]
    assert _label(backend, f)[0] != "valve"


def test_a_leaf_set_into_the_wall_whose_bottom_went_unseen_is_a_door_not_a_partition(backend):
    rng = np.random.default_rng(23)
    leaf = _features(plane(rng, [1.0, 2.05, 0.18 + 0.92], [1, 0, 0], [0, 0, 1], 0.8, 1.84), GREY)
    assert leaf["wall_setback_m"] == pytest.approx(0.05, abs=0.01)
    assert _label(backend, leaf)[0] == "door"
    on_line = _features(plane(rng, [1.0, 2.0, 0.18 + 0.92], [1, 0, 0], [0, 0, 1], 0.8, 1.84), GREY)
    assert _label(backend, on_line)[0] == "partition", "a front on the line of a wall plane stays a partition"
    front = _features(plane(rng, [1.0, 1.2, 0.18 + 0.92], [1, 0, 0], [0, 0, 1], 0.8, 1.84), GREY)
    assert "wall_setback_m" not in front and _confident(backend, front, "partition")


def test_a_short_thin_riser_on_clips_off_the_wall_is_a_pipe_and_a_bar_lying_on_the_wall_is_not(backend):
    rng = np.random.default_rng(21)
    riser = cylinder(rng, [1.0, 2.0 - 0.07, 1.1], [1.0, 2.0 - 0.07, 1.4], 0.015, n=24, arc=np.pi / 3, noise=0.005)
    f = _features(riser, (184, 115, 51))
    label, p = _label(backend, f)
    assert f["length_m"] < 0.4 and label == "pipe" and p >= 0.7
    edge = cylinder(rng, [1.0, 2.0 - 0.012, 1.1], [1.0, 2.0 - 0.012, 1.4], 0.01, n=24, arc=np.pi / 3, noise=0.005)
    label, p = _label(backend, _features(edge, (184, 115, 51)))
    assert label != "pipe" or p < 0.5


def test_a_bright_ceiling_panel_with_dark_slots_in_its_box_is_a_grille_not_a_light(backend):
    rng = np.random.default_rng(13)
    bars = plane(rng, [1.0, 1.0, 2.99], [1, 0, 0], [0, 1, 0], 0.4, 0.4, n=600)
    slots = plane(rng, [1.0, 1.0, 2.995], [1, 0, 0], [0, 1, 0], 0.38, 0.38, n=300)
    box = np.vstack([colour(len(bars), LAMP), colour(len(slots), (25, 25, 28))])
    f = _features(bars, LAMP, box_colors=box)
    assert f["box_dark_share"] == pytest.approx(1 / 3)
    assert _confident(backend, f, "vent")
    plain = _features(bars, LAMP, box_colors=colour(len(bars), LAMP))
    assert plain["box_dark_share"] == 0.0 and _confident(backend, plain, "light")
    assert "box_dark_share" not in _features(bars, LAMP)


def test_part_of_a_urinal_screen_off_its_wall_is_a_confident_partition_but_a_reveal_and_a_bowl_are_not(backend):
    rng = np.random.default_rng(31)
    outer = _features(plane(rng, [1.0, 2.0 - 0.35, 0.95], [0, 1, 0], [0, 0, 1], 0.25, 0.8, n=60), (200, 200, 205))
    assert not outer["touches_wall"] and _confident(backend, outer, "partition")
    lower = _features(plane(rng, [1.0, 2.0 - 0.225, 0.75], [0, 1, 0], [0, 0, 1], 0.45, 0.55, n=60), (200, 200, 205))
    assert _confident(backend, lower, "partition")
    reveal = _features(plane(rng, [1.0, 2.0 - 0.1, 1.6], [0, 1, 0], [0, 0, 1], 0.2, 1.0, n=200), GREY)
    assert not _confident(backend, reveal, "partition")
    bowl = _features(ellipsoid(rng, [1.25, 1.8, 0.75], [0.15, 0.18, 0.3], n=300), WHITE)
    assert _label(backend, bowl)[0] != "partition"


def scan_line(rng, x, y, z0, z1, step=0.045, noise=0.004):
    """A plumb line of scan points every `step` metres from z0 to z1 at (x, y): a plate scanned along its edge."""
    z = np.arange(z0, z1 + 1e-9, step)
    return np.column_stack([x + rng.normal(0, noise, len(z)), y + rng.normal(0, noise, len(z)), z])


def test_a_panel_edge_on_out_in_the_room_is_a_confident_partition_but_a_riser_or_a_leaf_at_a_wall_is_not(backend):
    rng = np.random.default_rng(41)
    assert _confident(backend, _features(scan_line(rng, 2.5, 1.0, 0.2, 2.0), (60, 80, 150)), "partition")
    assert not _confident(backend, _features(scan_line(rng, 2.5, 1.0, 0.2, 1.1), (60, 80, 150)), "partition")
    riser = _features(cylinder(rng, [3.93, 1.0, 0.2], [3.93, 1.0, 2.0], 0.02, n=200), GREY)
    assert not _confident(backend, riser, "partition")
    assert not _confident(backend, _features(scan_line(rng, 2.5, 1.0, 0.0, 2.0), GREY), "partition")
    assert not _confident(backend, _features(scan_line(rng, 2.5, 1.0, 0.2, 2.9), GREY), "partition")
    at_wall = _features(scan_line(rng, 2.5, 1.98, 0.2, 1.7), (175, 129, 83))
    assert not _confident(backend, at_wall, "partition"), "an open door leaf edge-on, its foot unseen"


def test_a_narrow_strip_of_a_urinal_screen_is_a_partition_and_a_wide_flat_screen_is_no_pipe(backend):
    rng = np.random.default_rng(43)
    strip = _features(plane(rng, [1.0, 2.0 - 0.25, 0.93], [0, 1, 0], [0, 0, 1], 0.11, 0.8, n=20), (200, 200, 205))
    assert _confident(backend, strip, "partition")
    lines = np.concatenate([plane(rng, [1.0, 2.0 - 0.28, z], [0, 1, 0], [0, 0, 1], 0.35, 0.01, n=12)
                            for z in np.arange(0.5, 1.36, 0.09)])
    screen = _features(lines, (200, 200, 205))
    assert _label(backend, screen)[0] == "partition"
    assert category_scores(screen)["pipe"] < 0.05
