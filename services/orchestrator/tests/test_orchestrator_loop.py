"""The loop's decisions on constructed state: stop criteria, operations chosen and the cameras they produce, N_max."""

from __future__ import annotations

import json

import numpy as np
import pytest

from asbuilt.core import cameras
from asbuilt.core.messages import SceneRef
from asbuilt.core.messages.graph import SceneGraph
from asbuilt.core.messages.reasoner import Operation, PipeEnd, ReasonResult
from asbuilt.core.scene.cloud import PointCloud
from asbuilt.orchestrator.lifting import Evidence, InstanceMap, project_points
from asbuilt.orchestrator.loop import SceneCache, SegmentJob, camera_dict
from asbuilt.orchestrator.settings import LoopSettings


def _job(tmp_path, *, n_max=5, coverage=0.95, box=None):
    rng = np.random.default_rng(0)
    box = rng.uniform([0, 0, 0], [4, 4, 2.5], (2000, 3)) if box is None else box
    scene = SceneRef(scan_id="s", splat_path=str(tmp_path / "splat.ply"), cloud_path=str(tmp_path / "cloud.ply"))
    doc = SegmentJob.new_doc("job-1", "segment", {"n_max": n_max, "coverage_threshold": coverage}, scene,
                             str(tmp_path / "out"), LoopSettings())
    doc["alignment"] = {"scale": 1.0, "rotation": np.eye(3).tolist(), "translation": [0, 0, 0]}
    doc["block"] = {"min": [0, 0, 0], "max": [4, 4, 2.5], "points": len(box)}
    doc["site"] = {"floor_z": 0.0, "ceiling_z": 2.5}
    cam = cameras.look_at([0.3, 0.3, 1.2], [2, 2, 1.2], width=96, height=72, fov_deg=80)
    doc["views"] = [{"id": 0, "kind": "initial", "camera": camera_dict(cam), "camera_cloud": camera_dict(cam),
                     "masks": [{"mask": 0, "bbox": [10, 10, 30, 30], "touches_border": False, "pixels": 400},
                               {"mask": 1, "bbox": [0, 20, 40, 40], "touches_border": True, "pixels": 800}],
                     "rgb": "views/000_rgb.png"}]
    events: list[dict] = []
    job = SegmentJob(doc, None, ports=None, emit=events.append,
                     scene_cache=SceneCache(cloud=PointCloud(xyz=box, rgb=np.full((len(box), 3), 200, np.uint8))))
    job.imap = InstanceMap(len(box))
    return job, box, cam, events


def _result(ends=(), ops=()):
    return ReasonResult(graph=SceneGraph(), ends=list(ends), operations=list(ops), consistent=not ends, confident=True)


def _near(box, centre, r):
    return np.nonzero(np.linalg.norm(box - centre, axis=1) < r)[0]


def test_stop_criteria_confidence_dangling_and_coverage(tmp_path):
    job, box, _, _ = _job(tmp_path)
    everything = np.arange(len(box))
    job.imap.add_observation(everything, Evidence(0, 0, 0.9, "wall", 0.95, len(box)))
    crit = job._criteria(_result())
    assert crit["confident"] and crit["dangling"] == 0 and crit["coverage"] == pytest.approx(1.0)
    end = PipeEnd(instance_id=0, end=1, point=(1, 1, 1), direction=(1, 0, 0), status="unexplained")
    assert job._criteria(_result([end]))["dangling"] == 1
    job.imap.add_observation(_near(box, [2, 2, 1], 0.8), Evidence(0, 1, 0.6, "unknown", 0.99, 0))
    crit = job._criteria(_result())
    assert not crit["confident"]
    assert crit["coverage"] < 1.0


def test_ambiguous_instance_gets_focus_with_optical_axis_through_it(tmp_path):
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    idx = _near(box, [2.0, 2.2, 1.0], 0.3)
    inst, _ = job.imap.add_observation(idx, Evidence(0, 0, 0.9, "vent", 0.6, len(idx)))
    n = job._plan_operations(_result(), job._criteria(_result()))
    assert n == 1
    spec = job.doc["pending"][0]
    assert spec["kind"] == "focus" and spec["target_key"] == f"instance:{inst}"
    from asbuilt.orchestrator.loop import camera_from

    new = camera_from(spec["camera"])
    c = box[idx].mean(axis=0)
    assert np.linalg.norm(new.position - c) < np.linalg.norm(cam.position - c)
    uv, z = project_points(new.K_array, new.world_to_camera_array, c[None])
    assert z[0] > 0
    assert uv[0] == pytest.approx([new.width / 2, new.height / 2], abs=1e-6)
    assert any(e["data"].get("step") == "operation" for e in events)


def test_truncated_instance_is_panned_along_its_axis(tmp_path):
    job, box, cam, _ = _job(tmp_path, coverage=0.0)
    idx = np.nonzero((np.abs(box[:, 1] - 2.0) < 0.1) & (np.abs(box[:, 2] - 2.2) < 0.1))[0]
    job.imap.add_observation(idx, Evidence(0, 1, 0.5, "pipe", 0.95, len(idx), truncated=True))
    job._plan_operations(_result(), job._criteria(_result()))
    spec = job.doc["pending"][0]
    assert spec["kind"] == "pan"
    from asbuilt.orchestrator.loop import camera_from

    new = camera_from(spec["camera"])
    np.testing.assert_allclose(new.world_to_camera_array[:3, :3], cam.world_to_camera_array[:3, :3], atol=1e-9)
    moved = new.position - cam.position
    assert abs(moved[0]) > 0.5 and abs(moved[1]) < 0.2 * abs(moved[0]), "pan follows the pipe's x axis"


def test_reasoner_orbit_keeps_distance_and_rotates_about_up(tmp_path):
    job, box, cam, _ = _job(tmp_path, coverage=0.0)
    target = np.array([2.0, 2.0, 1.2])
    op = Operation(id="op1", kind="orbit", target_key="end:3:1", instance_id=3, target=tuple(target), radius_m=0.4,
                   angle_deg=40.0, direction=(0, 0, 1), view_id=0, reason="look behind the column")
    job._plan_operations(_result(ops=[op]), {**job._criteria(_result()), "ambiguous": [], "coverage": 1.0})
    from asbuilt.orchestrator.loop import camera_from

    new = camera_from(job.doc["pending"][0]["camera"])
    focused = cameras.focus(cam, target, 0.4, 0.35 * min(cam.width, cam.height))
    d_old = np.linalg.norm(focused.position - target)
    assert np.linalg.norm(new.position - target) == pytest.approx(d_old, rel=1e-6)
    a = (focused.position - target)[:2]
    b = (new.position - target)[:2]
    ang = np.degrees(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b))
    assert ang == pytest.approx(40.0, abs=1e-4)


def _rooms_in_a_row(rng, walls_x, length):
    """A row of rooms 5 m deep and 2.6 m high, walls across at walls_x (m), floor and ceiling scanned."""
    def sheet(x0, x1, y0, y1, z0, z1, n):
        return rng.uniform([x0, y0, z0], [x1, y1, z1], (n, 3))
    parts = [sheet(0, length, -0.05, 0, 0, 2.6, 20000), sheet(0, length, 5, 5.05, 0, 2.6, 20000),
             sheet(-0.05, 0, 0, 5, 0, 2.6, 6000), sheet(length, length + 0.05, 0, 5, 0, 2.6, 6000),
             sheet(0, length, 0, 5, 0, 0, 30000), sheet(0, length, 0, 5, 2.6, 2.6, 30000)]
    parts += [sheet(x, x + 0.1, 0, 5, 0, 2.6, 6000) for x in walls_x]
    return np.concatenate(parts)


def test_a_block_of_more_rooms_than_max_stations_gets_a_station_and_views_for_each(tmp_path):
    rng = np.random.default_rng(1)
    budgets = []
    for walls_x, length in (([6.0], 9.0), ([6.0, 9.4], 12.5)):
        job, _, _, _ = _job(tmp_path, box=_rooms_in_a_row(rng, walls_x, length))
        job.doc["views"], job.doc["pending"] = [], []
        job._step_plan()
        stations = [s for s in job.doc["site"]["stations"] if "clearance_m" in s]
        assert len(stations) == len(walls_x) + 1
        ups = [s for s in job.doc["site"]["stations"] if s.get("mode") == "ceiling"]
        assert 0 < len(ups) <= job.loop.ceiling_looks * len(stations)
        budgets.append(job.view_budget)
    assert budgets == [2 * job.loop.views_per_station, 3 * job.loop.views_per_station]
    job.loop = job.loop.model_copy(update={"max_views": 40})
    job._step_plan()
    assert job.view_budget == 40, "max_views caps the budget whatever the rooms"


def test_n_max_caps_operations_per_target(tmp_path):
    job, box, _, events = _job(tmp_path, n_max=3, coverage=0.0)
    idx = _near(box, [2.0, 2.2, 1.0], 0.3)
    job.imap.add_observation(idx, Evidence(0, 0, 0.9, "light", 0.5, len(idx)))
    kinds = []
    for _ in range(5):
        n = job._plan_operations(_result(), job._criteria(_result()))
        kinds += [p["kind"] for p in job.doc["pending"]]
        job.doc["pending"] = []
        if n == 0:
            break
    assert len(kinds) == 3
    assert kinds[0] == "focus" and "orbit" in kinds
    assert job.doc["targets"]["instance:0"]["ops"] == 3
    assert any(e["data"].get("step") == "n_max" for e in events)


def test_uncovered_points_become_a_focus_on_the_gap(tmp_path):
    job, box, _, _ = _job(tmp_path, coverage=0.95)
    far = np.linalg.norm(box - [3.2, 3.2, 1.0], axis=1) > 0.9
    job.imap.add_observation(np.nonzero(far)[0], Evidence(0, 0, 0.9, "wall", 0.95, int(far.sum())))
    crit = job._criteria(_result())
    assert crit["coverage"] < 0.95
    job._plan_operations(_result(), crit)
    gaps = [p for p in job.doc["pending"] if p["target_key"].startswith("gap:")]
    assert gaps
    tgt = np.asarray(gaps[0]["operation"]["target"])
    assert np.linalg.norm(tgt - [3.2, 3.2, 1.0]) < 0.6


class _RulesLabeller:
    """The embedded rule-based VLM backend answering in process (the loop's label port without the bus)."""

    def __init__(self):
        from asbuilt.vlm_worker.heuristic import HeuristicBackend

        self.backend = HeuristicBackend(embeddings="off")
        self.asked: list[list[int]] = []

    def label(self, task, deadline_s):
        self.asked.append(list(task.mask_ids))
        return self.backend.answer(task)


def test_doubtful_pipe_runs_are_labelled_again_once_on_their_own_points(tmp_path):
    from asbuilt.orchestrator import overlay

    job, box, cam, events = _job(tmp_path, coverage=0.0)
    job.ports = _RulesLabeller()
    (job.ckpt.dir / "views").mkdir(parents=True, exist_ok=True)
    (job.ckpt.dir / "views" / "000_rgb.png").write_bytes(overlay.png_bytes(np.full((72, 96, 3), 128, np.uint8)))
    idx = _near(box, [2.0, 2.0, 1.2], 0.8)
    sure, _ = job.imap.add_observation(idx[: len(idx) // 2], Evidence(0, 0, 0.9, "pipe", 0.95, len(idx) // 2))
    unsure, _ = job.imap.add_observation(idx[len(idx) // 2:], Evidence(0, 1, 0.8, "pipe", 0.3, len(idx) - len(idx) // 2))
    runs = [{"instance": sure, "points": len(idx) // 2}, {"instance": unsure, "points": len(idx) - len(idx) // 2}]
    job._relabel_doubtful_runs(runs)
    assert job.ports.asked == [[1]], "only the run in doubt is asked about"
    assert len(job.imap.instances[unsure].evidence) == 2 and len(job.imap.instances[sure].evidence) == 1
    job._relabel_doubtful_runs(runs)
    assert len(job.ports.asked) == 1, "the same run is not asked again"
    job._relabel_doubtful_runs([{"instance": unsure, "points": 2 * runs[1]["points"]}])
    assert len(job.ports.asked) == 2, "a run that changed is asked again"
    assert any(e["data"].get("step") == "relabel" for e in events)


def test_a_focus_that_would_look_at_a_wall_moves_to_where_it_sees_its_target(tmp_path):
    from asbuilt.orchestrator.loop import camera_from
    from asbuilt.orchestrator.sightlines import Occupancy

    rng = np.random.default_rng(4)
    wall = np.c_[np.full(20000, 2.5) + rng.normal(0, 0.01, 20000), rng.uniform(0, 4, 20000), rng.uniform(0, 2.5, 20000)]
    job, box, cam, _ = _job(tmp_path, coverage=0.0)
    xyz = np.vstack([box, wall])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.imap = InstanceMap(len(xyz))
    target = np.array([3.2, 3.2, 1.2])
    op = Operation(id="op1", kind="focus", target_key="end:3:1", instance_id=3, target=tuple(target), radius_m=0.3,
                   view_id=0, reason="look at the pipe end")
    plain = cameras.focus(cam, target, 0.3, 0.35 * min(cam.width, cam.height))
    occ = Occupancy(xyz)
    assert not occ.clear(plain.position, target, 0.4), "the plain focus camera stands behind the wall"
    job._plan_operations(_result(ops=[op]), {**job._criteria(_result()), "ambiguous": [], "coverage": 1.0})
    new = camera_from(job.doc["pending"][0]["camera"])
    assert occ.clear(new.position, target, 0.4) and new.position[0] > 2.5
    uv, z = project_points(new.K_array, new.world_to_camera_array, target[None])
    assert z[0] > 0 and uv[0] == pytest.approx([new.width / 2, new.height / 2], abs=1e-6)


class _FixedAnswers:
    """A label port answering every numbered mask with the next (label, probability) of a script, in mask order."""

    def __init__(self, script):
        self.script = list(script)

    def label(self, task, deadline_s):
        from asbuilt.core.messages.vlm import LabelMasksAnswer, MaskLabel

        got = [MaskLabel(mask_id=m, label=lab, probability=p) for m, (lab, p) in zip(task.mask_ids, self.script)]
        self.script = self.script[len(got):]
        return LabelMasksAnswer(labels=got, model="fixed answers")


def test_a_cluster_off_the_ceiling_named_a_light_with_some_doubt_stays_a_light_but_a_guess_goes_back(tmp_path):
    from asbuilt.orchestrator import overlay

    job, box, cam, events = _job(tmp_path, coverage=0.0)
    (job.ckpt.dir / "views").mkdir(parents=True, exist_ok=True)
    (job.ckpt.dir / "views" / "000_rgb.png").write_bytes(overlay.png_bytes(np.full((72, 96, 3), 128, np.uint8)))
    g = np.arange(0.0, 0.6, 0.03)
    panel = np.array([[x, y, 2.46] for x in g for y in g])                  # 4 cm below the ceiling
    xyz = np.vstack([box[box[:, 2] < 2.4], panel + [1.6, 1.6, 0], panel + [2.4, 1.6, 0]])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 230, np.uint8)))
    job.imap = InstanceMap(len(xyz))
    n = len(xyz) - 2 * len(panel)
    ceiling, _ = job.imap.add_observation(np.arange(n, len(xyz)), Evidence(0, 0, 0.9, "ceiling", 0.95, 2 * len(panel)))
    job.ports = _FixedAnswers([("light", 0.83), ("light", 0.6)])
    job._surface_handover()
    owners = [set(job.imap.owner[n + k * len(panel): n + (k + 1) * len(panel)].tolist()) for k in range(2)]
    assert owners[1] == {ceiling}, "a light named at 0.6 goes back to the ceiling"
    (light,) = owners[0]
    assert light != ceiling and job.imap.instances[light].label == "light"
    assert not job.imap.instances[light].confident(0.7, 0.9), "kept, but flagged as doubtful"


def _view_png(job):
    from asbuilt.orchestrator import overlay

    (job.ckpt.dir / "views").mkdir(parents=True, exist_ok=True)
    (job.ckpt.dir / "views" / "000_rgb.png").write_bytes(overlay.png_bytes(np.full((72, 96, 3), 128, np.uint8)))


def test_overlapping_candidate_groups_that_are_refused_give_every_point_back_to_its_owner(tmp_path):
    job, box, cam, events = _job(tmp_path)
    _view_png(job)
    near = _near(box, [2, 2, 1.2], 0.8)
    held, _ = job.imap.add_observation(near[: len(near) // 2], Evidence(0, 0, 0.9, "wall", 0.95, len(near) // 2))
    before = job.imap.owner.copy()
    job.ports = _FixedAnswers([("unknown", 0.6)] * 4)
    tried, kept = job._candidates([near[: 2 * len(near) // 3], near[len(near) // 3:]], "overlapping groups", set())
    assert len(tried) == 2 and kept == []
    assert (job.imap.owner == before).all()
    assert set(job.imap.instances) == {held}


def _branch_with_drop(tmp_path, below, drop_z=(2.25, 2.21, 2.17, 2.13)):
    """A job whose scan is the floor, a level branch at 2.3 m, a drop under it (points at drop_z, one pipe instance
    with the branch) and the points `below` last: (job, events, xyz, pipe id)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    rng = np.random.default_rng(3)
    x = rng.uniform(1.0, 3.0, 300)
    a = rng.uniform(np.pi, 2 * np.pi, 300)
    run = np.stack([x, np.full(300, 2.0) + 0.025 * np.cos(a), 2.3 + 0.025 * np.sin(a)], 1)
    drop = np.array([[2.0, 2.0, z] for z in drop_z])
    floor = box[box[:, 2] < 1.5]
    xyz = np.vstack([floor, run, drop, below])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.doc["site"]["ceiling_z"] = 2.5
    job.imap = InstanceMap(len(xyz))
    n = len(floor)
    pipe, _ = job.imap.add_observation(np.arange(n, n + len(run) + len(drop)),
                                       Evidence(0, 0, 0.9, "pipe", 0.95, len(run) + len(drop)))
    return job, events, xyz, pipe


def test_a_drop_seen_as_two_points_above_a_thin_head_is_a_pipe_of_its_own_and_reported(tmp_path):
    from asbuilt.orchestrator.results import write_results

    job, events, xyz, pipe = _branch_with_drop(tmp_path, np.array([[2.0, 2.0, 2.12]]), drop_z=(2.25, 2.19))
    job._drop_columns()
    (h,) = set(job.imap.owner[-1:].tolist())
    (d,) = set(job.imap.owner[-3:-1].tolist())
    assert job.doc["columns"] == {str(d): "drop", str(h): "head"} and d != pipe
    job.doc["stop"] = {"reason": "test", "coverage": 0.0}
    job.doc["views"][0]["reason"] = "an initial look"
    write_results(job)
    labels = {e["id"]: e["label"] for e in json.loads((tmp_path / "out" / "segments.json").read_text())["instances"]}
    assert labels[d] == "pipe" and labels[h] == "sprinkler"


@pytest.mark.parametrize("answer", [("unknown", 0.6), ("sprinkler", 0.7)])
def test_a_drop_below_a_branch_is_cut_off_and_its_thin_head_named_by_it_and_reported(tmp_path, answer):
    from asbuilt.orchestrator.results import write_results

    head = np.array([[2.0, 2.01, 2.10], [2.01, 1.99, 2.08], [1.99, 2.0, 2.07]])
    job, events, xyz, pipe = _branch_with_drop(tmp_path, head)
    job.ports = _FixedAnswers([answer])
    job._drop_columns()
    head_ids = set(job.imap.owner[len(xyz) - len(head):].tolist())
    drop_ids = set(job.imap.owner[len(xyz) - len(head) - 4: len(xyz) - len(head)].tolist())
    assert len(head_ids) == 1 and len(drop_ids) == 1 and head_ids != drop_ids != {pipe}
    (h,), (d,) = head_ids, drop_ids
    assert job.imap.instances[h].label == "sprinkler" and not job.imap.instances[h].confident(0.7, 0.9)
    assert job.imap.instances[d].label == "pipe"
    assert job.doc["columns"] == {str(d): "drop", str(h): "head"}
    n_floor = len(xyz) - len(head) - 4 - 300
    run_x = xyz[n_floor: n_floor + 300, 0]
    sides = [set(job.imap.owner[n_floor: n_floor + 300][m].tolist()) for m in (run_x < 1.95, run_x > 2.05)]
    assert len(sides[0]) == len(sides[1]) == 1 and sides[0] != sides[1], "the drop leaves the run mid-way: a tee"
    assert np.allclose(job.doc["tees"][-1][:2], [2.0, 2.0], atol=0.05)
    job.doc["stop"] = {"reason": "test", "coverage": 0.0}
    job.doc["views"][0]["reason"] = "an initial look"
    write_results(job)
    seg = json.loads((tmp_path / "out" / "segments.json").read_text())
    labels = {e["id"]: e["label"] for e in seg["instances"]}
    assert labels[h] == "sprinkler" and labels[d] == "pipe", "3 and 4 points, reported as the column's parts"


def _leaf_halves(job, box):
    """A 0.84 x 2.0 m leaf 4 cm off a wall at y = 0, sampled every 4 cm, its halves x < 1.42 and x >= 1.42."""
    g = np.arange(1.0, 1.84, 0.04)
    leaf = np.array([[x, 0.04, z] for x in g for z in np.arange(0.0, 2.0, 0.04)])
    xyz = np.vstack([box[box[:, 1] > 1.0], leaf])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.imap = InstanceMap(len(xyz))
    facing = cameras.look_at([1.4, 2.5, 1.0], [1.4, 0.0, 1.0], width=96, height=72, fov_deg=80)
    job.doc["views"][0]["camera_cloud"] = camera_dict(facing)
    n = len(xyz) - len(leaf)
    left = n + np.nonzero(leaf[:, 0] < 1.42)[0]
    right = n + np.nonzero(leaf[:, 0] >= 1.42)[0]
    return xyz, left, right


def _piece_beside_a_door(tmp_path, door_probability):
    """A job whose leaf is an unnamed half and a half named door: (job, events, left, right, piece id, door id)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    xyz, left, right = _leaf_halves(job, box)
    piece, _ = job.imap.add_observation(left, Evidence(0, 0, 0.8, "unknown", 0.6, len(left)))
    door, _ = job.imap.add_observation(right, Evidence(0, 1, 0.8, "door", door_probability, len(right)))
    return job, events, left, right, piece, door


def test_two_unnamed_halves_stay_apart_whatever_the_vlm_would_name_them(tmp_path):
    job, events, left, right, a, b = _piece_beside_a_door(tmp_path, 0.5)
    job.ports = _FixedAnswers([("door", 0.97)])
    job._join_weak_pieces()
    assert set(job.imap.owner[left].tolist()) == {a} and set(job.imap.owner[right].tolist()) == {b}
    assert job.ports.script == [("door", 0.97)], "not even asked"


def test_an_unnamed_piece_joins_a_named_fixture_only_when_the_whole_is_named_that_fixture_as_surely(tmp_path):
    job, events, left, right, piece, door = _piece_beside_a_door(tmp_path, 0.9)
    job.ports = _FixedAnswers([("door", 0.8)])
    job._join_weak_pieces()
    assert set(job.imap.owner[left].tolist()) == {piece}, "named less surely than the door alone: apart"
    job.ports = _FixedAnswers([("door", 0.88)])
    job._join_weak_pieces()
    (whole,) = set(job.imap.owner[np.r_[left, right]].tolist())
    assert job.imap.instances[whole].label == "door"
    assert any(e["data"].get("step") == "merge_fragments" and e["data"].get("joined") for e in events)


def test_a_grille_the_ceiling_swallowed_is_tried_as_a_vent_once(tmp_path):
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    g = np.arange(1.0, 2.2, 0.02)
    ceiling = np.array([[x, y, 2.5] for x in g for y in g])
    xyz = np.vstack([box[box[:, 2] < 2.3], ceiling])
    rgb = np.full((len(xyz), 3), 235, np.uint8)
    n = len(xyz) - len(ceiling)
    grille = n + np.nonzero((ceiling[:, 0] > 1.5) & (ceiling[:, 0] < 1.8) & (ceiling[:, 1] > 1.5)
                            & (ceiling[:, 1] < 1.8))[0]
    rgb[grille[::2]] = 25
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=rgb))
    job.imap = InstanceMap(len(xyz))
    held, _ = job.imap.add_observation(np.arange(n, len(xyz)), Evidence(0, 0, 0.9, "ceiling", 0.95, len(ceiling)))
    job.ports = _FixedAnswers([("vent", 0.8)])
    job._surface_grilles()
    (vent,) = set(job.imap.owner[grille].tolist())
    assert vent != held and job.imap.instances[vent].label == "vent"
    job.ports = _FixedAnswers([])
    job.imap.owner[grille] = held
    job._surface_grilles()
    assert set(job.imap.owner[grille].tolist()) == {held}, "a patch is asked about once"


def test_a_two_point_head_under_a_drop_is_named_by_the_drop_but_a_lone_pair_under_a_run_is_not(tmp_path):
    from asbuilt.orchestrator.results import write_results

    head = np.array([[2.0, 2.01, 2.07], [2.01, 1.99, 2.06]])
    pair = np.array([[1.5, 2.0, 2.25], [1.51, 2.0, 2.24]])
    job, events, xyz, _ = _branch_with_drop(tmp_path, np.vstack([head, pair]))
    job.ports = _FixedAnswers([])
    job._drop_columns()
    (h,) = set(job.imap.owner[len(xyz) - 4: len(xyz) - 2].tolist())
    assert job.imap.instances[h].label == "sprinkler" and not job.imap.instances[h].confident(0.7, 0.9)
    assert set(job.imap.owner[len(xyz) - 2:].tolist()) == {-1}, "two points under a run with no drop above"
    job.doc["stop"] = {"reason": "test", "coverage": 0.0}
    job.doc["views"][0]["reason"] = "an initial look"
    write_results(job)
    seg = json.loads((tmp_path / "out" / "segments.json").read_text())
    assert {e["id"]: e["label"] for e in seg["instances"]}[h] == "sprinkler"


def _asked_again(tmp_path, label: str, probability: float, answer, radius: float = 0.6):
    """A job holding one instance of `label` named with `probability` (the box's points within radius m of a
    point facing the view), whose labeller answers `answer`; (job, instance id)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    facing = cameras.look_at([2.0, 3.5, 1.2], [2.0, 0.0, 1.2], width=96, height=72, fov_deg=80)
    job.doc["views"][0]["camera_cloud"] = camera_dict(facing)
    idx = _near(box, [2.0, 1.0, 1.2], radius)
    inst, _ = job.imap.add_observation(idx, Evidence(0, 0, 0.93, label, probability, len(idx)))
    job.ports = _FixedAnswers([answer])
    return job, inst


@pytest.mark.parametrize("answer,taken", [(("partition", 0.97), True), (("door", 0.97), False),
                                          (("partition", 0.7), False)])
def test_a_label_too_weak_to_report_is_asked_again_and_taken_only_when_the_same_label_comes_back_sure(
        tmp_path, answer, taken):
    job, inst = _asked_again(tmp_path, "partition", 0.58, answer)
    job._relabel_unknowns()
    got = job.imap.instances[inst]
    assert (got.label == "partition" and got.probability >= 0.9) == taken
    if not taken:
        assert len(got.evidence) == 1 and got.probability == pytest.approx(0.58)
    job.ports = _RulesLabeller()
    job._relabel_unknowns()
    assert job.ports.asked == [], "asked once while its points stay"


@pytest.mark.parametrize("answer,radius,taken", [(("sprinkler", 0.95), 0.6, True), (("basin", 0.95), 0.6, True),
                                                 (("window", 0.97), 0.6, False), (("basin", 0.8), 0.6, False),
                                                 (("urinal", 0.97), 0.6, True), (("urinal", 0.97), 0.5, False)])
def test_an_unnamed_instance_asked_again_takes_only_a_device_a_basin_or_a_whole_urinal_named_sure(
        tmp_path, answer, radius, taken):
    from asbuilt.orchestrator.rounds import URINAL_MIN_POINTS

    job, inst = _asked_again(tmp_path, "unknown", 0.6, answer, radius)
    n = len(job.imap.points_of(inst))
    assert (n >= URINAL_MIN_POINTS) == (radius > 0.55) and n >= job.loop.min_instance_points, n
    job._relabel_unknowns()
    got = job.imap.instances[inst]
    assert (got.label == answer[0]) == taken
    if not taken:
        assert got.label == "unknown" and len(got.evidence) == 1


def test_the_scene_finds_the_points_in_a_box_as_a_scan_over_all_of_them_does():
    rng = np.random.default_rng(3)
    xyz = rng.uniform([-2, -2, 0], [2, 2, 3], (5000, 3))
    xyz[::97] = np.nan
    xyz[5:60, 0] = 0.5
    scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    for lo, hi in [([0.5, -1, 0], [0.5, 1, 3]), ([-0.3, -0.2, 1.0], [0.9, 1.4, 1.6]), ([3, 3, 3], [4, 4, 4]),
                   ([-5, -5, -5], [5, 5, 5])]:
        lo, hi = np.array(lo, float), np.array(hi, float)
        with np.errstate(invalid="ignore"):
            want = np.nonzero(np.all((xyz >= lo) & (xyz <= hi), axis=1))[0]
        assert np.array_equal(scene.in_box(lo, hi), want)


def _riser_with_wall(tmp_path, label, probability):
    """A job whose scan is the floor, a riser 8 cm off a wall at x = 3 and the wall patch behind it, the riser
    and the patch one instance named `label` at `probability`: (job, xyz, instance id, riser indices)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    z = np.arange(0.6, 1.8, 0.02)
    a = np.linspace(np.pi / 2, 3 * np.pi / 2, 7)
    riser = np.array([[2.92 + 0.02 * np.cos(t), 2.0 + 0.02 * np.sin(t), h] for h in z for t in a])
    wall = np.array([[3.0, y, h] for y in np.arange(1.7, 2.3, 0.02) for h in np.arange(0.6, 1.8, 0.04)])
    floor = box[box[:, 2] < 0.3]
    xyz = np.vstack([floor, riser, wall])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.doc["site"]["walls"] = [[1.0, 0.0, 0.0, -3.0]]
    job.imap = InstanceMap(len(xyz))
    n = len(floor)
    held, _ = job.imap.add_observation(np.arange(n, len(xyz)), Evidence(0, 0, 0.9, label, probability, len(xyz) - n))
    return job, xyz, held, np.arange(n, n + len(riser))


def _answered_pipe(job, riser, held):
    """Runs the weak-run search with the VLM naming the riser a pipe; asserts the riser leaves `held` as a pipe."""
    job.ports = _FixedAnswers([("pipe", 0.95)])
    job._weak_runs(job._site_planes())
    (pipe,) = set(job.imap.owner[riser].tolist())
    assert pipe != held and job.imap.instances[pipe].label == "pipe"


def test_a_riser_a_mask_took_with_its_wall_as_a_doubtful_door_is_tried_as_a_pipe_and_asked_about_once(tmp_path):
    job, xyz, door, riser = _riser_with_wall(tmp_path, "door", 0.5)
    _answered_pipe(job, riser, door)
    assert set(job.imap.owner[riser[-1] + 1:].tolist()) == {door}, "the wall patch stays with the door"
    job, xyz, door, riser = _riser_with_wall(tmp_path / "b", "door", 0.5)
    job.ports = _FixedAnswers([("door", 0.95)])
    job._weak_runs(job._site_planes())
    assert set(job.imap.owner[riser].tolist()) == {door}, "named a door again: it keeps its points"
    job.ports = _FixedAnswers([])
    job._weak_runs(job._site_planes())
    assert job.doc["weak_runs"] == {str(door): len(job.imap.points_of(door))}


def test_a_riser_in_a_door_named_strongly_enough_to_report_but_in_doubt_is_tried_as_a_pipe(tmp_path):
    job, xyz, door, riser = _riser_with_wall(tmp_path, "door", 0.75)
    _answered_pipe(job, riser, door)
    job, xyz, basin, riser = _riser_with_wall(tmp_path / "b", "basin", 0.75)
    job.ports = _FixedAnswers([("pipe", 0.95)])
    job._weak_runs(job._site_planes())
    assert set(job.imap.owner[riser].tolist()) == {basin}, "only doors, windows and partitions in doubt are asked"


def test_the_runs_of_a_door_named_surely_are_not_asked_about(tmp_path):
    job, xyz, door, riser = _riser_with_wall(tmp_path, "door", 0.95)
    job.ports = _FixedAnswers([("pipe", 0.95)])
    job._weak_runs(job._site_planes())
    assert set(job.imap.owner[riser].tolist()) == {door} and job.doc.get("weak_runs") == {}


def _grille_with_ceiling(tmp_path, probability):
    """A job whose scan is the floor and a ceiling patch at 2.5 m with a grille hanging 3 cm under it, the grille
    and the patch one instance named vent at `probability`: (job, instance id, grille indices, patch indices)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    g = np.arange(1.2, 2.8, 0.03)
    patch = np.array([[x, y, 2.5] for x in g for y in g if not (1.8 <= x <= 2.2 and 1.8 <= y <= 2.2)])
    grille = np.array([[x, y, 2.47] for x in np.arange(1.8, 2.2, 0.02) for y in np.arange(1.8, 2.2, 0.02)])
    floor = box[box[:, 2] < 0.3]
    xyz = np.vstack([floor, grille, patch])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.imap = InstanceMap(len(xyz))
    n = len(floor)
    held, _ = job.imap.add_observation(np.arange(n, len(xyz)), Evidence(0, 0, 0.9, "vent", probability, len(xyz) - n))
    return job, held, np.arange(n, n + len(grille)), np.arange(n + len(grille), len(xyz))


def test_a_weakly_named_grille_with_the_ceiling_around_it_is_cropped_to_its_part_off_the_ceiling(tmp_path):
    job, vent, grille, patch = _grille_with_ceiling(tmp_path, 0.55)
    job.ports = _FixedAnswers([("vent", 0.95)])
    job._crop_weak_fixtures()
    (cropped,) = set(job.imap.owner[grille].tolist())
    assert cropped != vent and job.imap.instances[cropped].label == "vent"
    assert (job.imap.owner[patch] == vent).mean() > 0.9, "the ceiling around it stays behind"
    job.ports = _FixedAnswers([])
    job._crop_weak_fixtures()
    job, vent, grille, patch = _grille_with_ceiling(tmp_path / "b", 0.55)
    job.ports = _FixedAnswers([("light", 0.95)])
    job._crop_weak_fixtures()
    assert set(job.imap.owner[grille].tolist()) == {vent}, "named something else: the crop gives its points back"
    job, vent, grille, patch = _grille_with_ceiling(tmp_path / "c", 0.95)
    job.ports = _FixedAnswers([("vent", 0.95)])
    job._crop_weak_fixtures()
    assert set(job.imap.owner[grille].tolist()) == {vent} and job.doc.get("crops_asked") == {}


def test_a_riser_an_unknown_mask_took_with_its_wall_is_tried_as_an_object_and_asked_about_once(tmp_path):
    job, xyz, unknown, riser = _riser_with_wall(tmp_path, "unknown", 0.6)
    job.ports = _FixedAnswers([("pipe", 0.95)])
    job._unknown_parts()
    (pipe,) = set(job.imap.owner[riser].tolist())
    assert pipe != unknown and job.imap.instances[pipe].label == "pipe"
    assert set(job.imap.owner[riser[-1] + 1:].tolist()) == {unknown}, "the wall patch stays unknown"
    job, xyz, unknown, riser = _riser_with_wall(tmp_path / "b", "unknown", 0.6)
    job.ports = _FixedAnswers([("wall", 0.95)])
    job._unknown_parts()
    assert set(job.imap.owner[riser].tolist()) == {unknown}, "named a surface: it gives its points back"
    job.ports = _FixedAnswers([])
    job._unknown_parts()
    assert job.doc["unknown_parts"] == {str(unknown): len(job.imap.points_of(unknown))}
    job, xyz, door, riser = _riser_with_wall(tmp_path / "c", "door", 0.5)
    job.ports = _FixedAnswers([("pipe", 0.95)])
    job._unknown_parts()
    assert set(job.imap.owner[riser].tolist()) == {door}, "a named instance is not an unknown's part"


def _lines_in_a_sheet(tmp_path, label, *, round_m=0.0, one=False):
    """A job whose scan is the floor, a wall patch at x = 3 and five plumb lines 9 cm apart in the plane x = 2
    (with round_m, each a pipe of that radius facing -x), each line one instance named `label` (with `one`, the
    lines and the wall patch one instance): (job, xyz, line ids, line indices)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    rng = np.random.default_rng(7)
    z = np.arange(0.2, 2.0, 0.04)
    arc = np.linspace(np.pi / 2, 3 * np.pi / 2, 5) if round_m else np.zeros(1)
    lines = [np.array([[2.0 + round_m * np.cos(t), y + round_m * np.sin(t), h] for h in z for t in arc])
             + rng.normal(0, 0.001, (len(z) * len(arc), 3)) for y in 1.0 + 0.09 * np.arange(5)]
    wall = np.array([[3.0, y, h] for y in np.arange(0.8, 1.6, 0.04) for h in np.arange(0.2, 2.0, 0.08)])
    floor = box[box[:, 2] < 0.1]
    xyz = np.vstack([floor, *lines, wall])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.doc["site"]["walls"] = [[1.0, 0.0, 0.0, -3.0]]
    job.imap = InstanceMap(len(xyz))
    ends = len(floor) + np.cumsum([0] + [len(line) for line in lines])
    idx = [np.arange(a, b) for a, b in zip(ends[:-1], ends[1:])]
    if one:
        held, _ = job.imap.add_observation(np.arange(len(floor), len(xyz)), Evidence(0, 0, 0.9, label, 0.6, 1))
        return job, xyz, [held] * len(lines), idx
    ids = [job.imap.add_observation(k, Evidence(0, m, 0.9, label, 0.84, len(k)))[0] for m, k in enumerate(idx)]
    return job, xyz, ids, idx


def test_pipes_lying_as_scan_lines_in_one_thin_sheet_become_one_unnamed_instance_or_the_object_named(tmp_path):
    job, xyz, ids, lines = _lines_in_a_sheet(tmp_path, "pipe")
    job.ports = _FixedAnswers([("unknown", 0.6)])
    job._pipe_sheets()
    (sheet,) = set(job.imap.owner[np.concatenate(lines)].tolist())
    assert sheet not in ids and job.imap.instances[sheet].label == "unknown"
    assert job.imap.instances[sheet].views == [0], "the lines' observations stay with the sheet"
    job, xyz, ids, lines = _lines_in_a_sheet(tmp_path / "b", "pipe")
    job.ports = _FixedAnswers([("partition", 0.95)])
    job._pipe_sheets()
    (sheet,) = set(job.imap.owner[np.concatenate(lines)].tolist())
    assert job.imap.instances[sheet].label == "partition"
    job, xyz, ids, lines = _lines_in_a_sheet(tmp_path / "c", "pipe", round_m=0.02)
    job.ports = _FixedAnswers([("partition", 0.95)])
    job._pipe_sheets()
    assert [set(job.imap.owner[k].tolist()) for k in lines] == [{i} for i in ids], "round pipes side by side stay"


def test_an_unknowns_parts_lying_in_one_thin_sheet_are_asked_about_together_and_never_as_pipes(tmp_path):
    job, xyz, ids, lines = _lines_in_a_sheet(tmp_path, "unknown", one=True)
    job.ports = _FixedAnswers([("pipe", 0.95)] * 5)
    job._unknown_parts()
    assert job.ports.script == [("pipe", 0.95)] * 4, "one question for the sheet"
    assert set(job.imap.owner[np.concatenate(lines)].tolist()) == {ids[0]}, "the sheet named a pipe: refused"
    job, xyz, ids, lines = _lines_in_a_sheet(tmp_path / "b", "unknown", one=True)
    job.ports = _FixedAnswers([("partition", 0.95)])
    job._unknown_parts()
    (sheet,) = set(job.imap.owner[np.concatenate(lines)].tolist())
    assert job.imap.instances[sheet].label == "partition"


def _unknown_corner(tmp_path, *, side=True):
    """A job whose scan is the floor and a cubicle row's corner, a front in y = 2 and (with `side`) a side in
    x = 2 behind it, 0.15-2.0 m up, one instance named unknown: (job, front indices, side indices)."""
    job, box, cam, events = _job(tmp_path, coverage=0.0)
    _view_png(job)
    rng = np.random.default_rng(3)
    front = rng.uniform((1.0, 2.0, 0.15), (2.0, 2.0, 2.0), (900, 3))
    back = rng.uniform((2.0, 2.0, 0.15), (2.0, 3.4, 2.0), (1200 if side else 0, 3))
    floor = box[box[:, 2] < 0.1]
    xyz = np.vstack([floor, front, back])
    job._scene = SceneCache(cloud=PointCloud(xyz=xyz, rgb=np.full((len(xyz), 3), 200, np.uint8)))
    job.imap = InstanceMap(len(xyz))
    n = len(floor)
    job.imap.add_observation(np.arange(n, len(xyz)), Evidence(0, 0, 0.9, "unknown", 0.6, len(xyz) - n))
    return job, np.arange(n, n + len(front)), np.arange(n + len(front), len(xyz))


def test_the_plates_of_an_unknown_cubicle_corner_are_tried_as_objects_and_a_single_plate_is_not(tmp_path):
    job, front, side = _unknown_corner(tmp_path)
    job.ports = _FixedAnswers([("partition", 0.95), ("partition", 0.95)])
    job._unknown_plates()
    owners = [np.bincount(job.imap.owner[k]).argmax() for k in (front, side)]
    assert all((job.imap.owner[k] == o).mean() > 0.95 for k, o in zip((front, side), owners))
    assert owners[0] != owners[1] and {job.imap.instances[o].label for o in owners} == {"partition"}
    job.ports = _FixedAnswers([("partition", 0.95)])
    job._unknown_plates()
    assert job.ports.script == [("partition", 0.95)], "asked once per change of its points"
    job, front, side = _unknown_corner(tmp_path / "b", side=False)
    job.ports = _FixedAnswers([("partition", 0.95)])
    job._unknown_plates()
    assert job.ports.script == [("partition", 0.95)], "one plate alone is not cut out of itself"


@pytest.mark.parametrize("converged, settles", [(True, 1), (False, 2)])
def test_a_job_stopping_with_targets_open_settles_its_instances_once_more_but_a_converged_one_does_not(
        tmp_path, monkeypatch, converged, settles):
    job, box, _, events = _job(tmp_path, coverage=0.0)
    job.imap.add_observation(np.arange(len(box)), Evidence(0, 0, 0.9, "wall", 0.95 if converged else 0.5, len(box)))
    job.doc["round"] = job.loop.max_rounds - 1
    calls = []
    monkeypatch.setattr(job, "_settle_instances", lambda: calls.append("settle"))
    monkeypatch.setattr(job, "_reason", lambda: calls.append("reason") or _result())
    job._step_reason()
    assert calls.count("settle") == settles and calls[-1] == "reason", "the results' graph is reasoned on last"
    assert job.doc["phase"] == "finalize"
    assert any(e["data"].get("step") == "settle" for e in events) == (settles == 2)


@pytest.mark.parametrize("z0,tall,apart", [(0.1, 1.8, True), (0.45, 0.88, False)])
def test_a_seam_parts_two_plates_of_a_cubicle_row_but_not_the_pieces_of_a_low_free_screen(tmp_path, z0, tall, apart):
    from asbuilt.orchestrator.plates import seam_between

    rng = np.random.default_rng(4)

    def plate(x0, x1, y, step=0.012):
        x, z = np.meshgrid(np.arange(x0, x1, step), np.arange(z0, z0 + tall, step))
        return np.c_[x.ravel(), np.full(x.size, y), z.ravel()] + rng.normal(0, 0.004, (x.size, 3))

    a, b, joint = plate(0.0, 0.885, 1.52), plate(0.915, 1.8, 1.52), plate(0.89, 0.91, 1.545)
    pts = np.vstack([a, b, joint])
    assert seam_between(a, b, context=joint), "the scan sees into the joint between them"
    job, _, _, _ = _job(tmp_path, box=pts)
    job._hidden = []
    ids = [job.imap.add_observation(idx, Evidence(0, k, 0.9, lab, 0.95, len(idx)))[0] for k, (idx, lab) in enumerate(
        [(np.arange(len(a)), "partition"), (np.arange(len(a), len(a) + len(b)), "partition"),
         (np.arange(len(a) + len(b), len(pts)), "unknown")])]
    assert job._seam_apart(ids[0], ids[1]) == apart


def test_before_the_results_a_collar_proud_of_its_run_joins_it_and_a_stub_beside_it_stays(tmp_path):
    rng = np.random.default_rng(6)
    ang = np.linspace(-np.pi / 2, np.pi / 2, 5)

    def half_ring(x0, x1, r):
        tt, aa = np.meshgrid(np.arange(x0, x1, 0.02), ang)
        return np.c_[tt.ravel(), r * np.cos(aa).ravel(), 2.3 + r * np.sin(aa).ravel()]

    run, collar = half_ring(0.0, 2.0, 0.025), half_ring(0.9, 0.98, 0.06)
    stub = np.array([[1.5, 0.06, 2.3], [1.52, 0.06, 2.3]])
    pts = np.vstack([run, collar, stub]) + rng.normal(0, 0.002, (len(run) + len(collar) + 2, 3))
    job, _, _, events = _job(tmp_path, box=pts)
    cut = np.cumsum([len(run), len(collar), len(stub)])
    ids = [job.imap.add_observation(np.arange(a, b), Evidence(0, k, 0.9, "pipe", 0.95, b - a))[0]
           for k, (a, b) in enumerate(zip([0, *cut[:-1]], cut))]
    assert len(collar) >= 5
    job._proud_pipe_pieces()
    assert (job.imap.owner[: cut[1]] == ids[0]).all() and ids[1] not in job.imap.instances
    assert (job.imap.owner[cut[1]:] == ids[2]).all(), "a two-point stub is never a run's collar"
