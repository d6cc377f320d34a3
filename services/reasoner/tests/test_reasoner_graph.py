"""Scene-graph edges on constructed pipe networks and rooms, with their geometric evidence."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.messages.reasoner import ReasonRequest, SiteContext
from asbuilt.reasoner.graph import matches, role_of
from asbuilt.reasoner.service import Reasoner
from asbuilt.reasoner.settings import ReasonerSettings

R = 0.03


def reason(instances, **kw):
    return Reasoner(ReasonerSettings()).reason(ReasonRequest(instances=instances, **kw))


def edges_of(result, relation):
    return [e for e in result.graph.edges if e.relation == relation]


def end_status(result, pipe, end=None):
    return {(e.instance_id, e.end): e.status for e in result.ends
            if e.instance_id == pipe and (end is None or e.end == end)}


def test_t_branch_connects_at_the_joint_on_the_run_axis(rng, geo):
    run = geo.instance(1, "pipe", geo.pipe(rng, [0, 0, 2.5], [2, 0, 2.5], 0.05, arc=np.pi))
    branch = geo.instance(2, "water pipe", geo.pipe(rng, [1.0, 0.05, 2.5], [1.0, 1.2, 2.5], R))
    res = reason([run, branch])
    [edge] = edges_of(res, "connects")
    assert (edge.source, edge.target) == (2, 1)
    ev = edge.evidence
    assert ev["kind"] == "tee" and ev["target_end"] is None
    assert ev["angle_deg"] == pytest.approx(90, abs=2)
    assert np.allclose(ev["joint"], [1.0, 0, 2.5], atol=0.03)
    assert ev["distance_to_axis_m"] <= ev["tolerance_m"]
    branch_end = 0 if abs(res.graph.nodes[1].primitive["start"][1]) < 0.5 else 1
    assert ev["source_end"] == branch_end
    assert end_status(res, 2, branch_end)[(2, branch_end)] == "connected"


def test_elbow_joins_end_to_end_at_the_corner(rng, geo):
    a = geo.instance(1, "pipe", geo.pipe(rng, [0, 0, 2.5], [1.0 - R, 0, 2.5], R))
    b = geo.instance(2, "pipe", geo.pipe(rng, [1.0, R, 2.5], [1.0, 1.0, 2.5], R))
    res = reason([a, b])
    [edge] = edges_of(res, "connects")
    assert edge.evidence["kind"] in ("end_to_end", "elbow")
    assert edge.evidence["angle_deg"] == pytest.approx(90, abs=2)
    assert np.allclose(edge.evidence["joint"], [1.0, 0, 2.5], atol=0.05)
    assert edge.evidence["target_end"] in (0, 1) and edge.evidence["source_end"] in (0, 1)


def test_elbow_with_an_unsegmented_fitting_joins_at_the_axes_corner(rng, geo):
    a = geo.instance(1, "pipe", geo.pipe(rng, [0, 0, 2.5], [0.9, 0, 2.5], R))
    b = geo.instance(2, "pipe", geo.pipe(rng, [1.0, 0.1, 2.5], [1.0, 1.0, 2.5], R))
    [edge] = edges_of(reason([a, b]), "connects")
    assert edge.evidence["kind"] == "elbow"
    assert np.allclose(edge.evidence["joint"], [1.0, 0, 2.5], atol=0.02)
    assert edge.evidence["distance_m"] <= edge.evidence["tolerance_m"]


def test_pipes_far_apart_do_not_connect(rng, geo):
    a = geo.instance(1, "pipe", geo.pipe(rng, [0, 0, 2.5], [1.0, 0, 2.5], R))
    b = geo.instance(2, "pipe", geo.pipe(rng, [1.3, 0.3, 2.5], [1.3, 1.0, 2.5], R))
    assert edges_of(reason([a, b]), "connects") == []


def test_pipe_entering_a_wall_terminates_at_it(rng, geo):
    wall = geo.instance(10, "wall", geo.rect(rng, [0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 2.0, 1.5, n=2500))
    pipe = geo.instance(1, "pipe", geo.pipe(rng, [0.3, 0.5, 2.0], [0.3, 2.0, 2.0], R))
    res = reason([wall, pipe])
    [edge] = edges_of(res, "terminates_at")
    assert (edge.source, edge.target) == (1, 10)
    assert edge.evidence["incidence_deg"] == pytest.approx(90, abs=2)
    assert edge.evidence["distance_m"] <= edge.evidence["tolerance_m"]
    assert np.allclose(edge.evidence["point"], [0.3, 2.0, 2.0], atol=0.03)
    assert edges_of(res, "attached_to") == []


def test_pipe_beside_a_wall_opening_does_not_terminate_outside_its_extent(rng, geo):
    wall = geo.instance(10, "wall", geo.rect(rng, [0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 1.0, 1.5, n=2000))
    pipe = geo.instance(1, "pipe", geo.pipe(rng, [2.0, 0.5, 2.0], [2.0, 2.0, 2.0], R))
    assert edges_of(reason([wall, pipe]), "terminates_at") == []


def test_pipe_ending_at_a_sprinkler_ends_with_it(rng, geo):
    pipe = geo.instance(1, "pipe", geo.pipe(rng, [1, 1, 2.98], [1, 1, 2.5], R))
    head = geo.instance(5, "sprinkler", geo.blob(rng, [1, 1, 2.47], 0.03))
    res = reason([pipe, head], site=SiteContext(floor_z=0.0, ceiling_z=3.0))
    [edge] = edges_of(res, "ends_with")
    assert (edge.source, edge.target) == (1, 5) and edge.evidence["device"] == "sprinkler"
    assert edge.evidence["distance_m"] <= edge.evidence["tolerance_m"]
    statuses = end_status(res, 1)
    assert sorted(statuses.values()) == ["capped", "terminated"]
    [ceiling] = edges_of(res, "terminates_at")
    assert ceiling.target == -1 and ceiling.evidence["surface"] == "site_ceiling"


def test_pipe_along_a_wall_is_attached_to_it(rng, geo):
    wall = geo.instance(10, "wall", geo.rect(rng, [1.0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 2.0, 1.5, n=2500))
    pipe = geo.instance(1, "pipe", geo.pipe(rng, [0.0, 2.0 - 0.08, 2.2], [2.0, 2.0 - 0.08, 2.2], R))
    res = reason([wall, pipe])
    [edge] = edges_of(res, "attached_to")
    assert (edge.source, edge.target) == (1, 10)
    assert edge.evidence["gap_m"] == pytest.approx(0.08 - R, abs=0.01)
    assert edge.evidence["parallel_deviation_deg"] < 2 and edge.evidence["overlap"] == 1.0
    assert edges_of(res, "terminates_at") == []


def test_dangling_pipe_in_mid_air_has_no_end_relation(rng, geo):
    wall = geo.instance(10, "wall", geo.rect(rng, [0, 3.0, 1.5], [1, 0, 0], [0, 0, 1], 2.0, 1.5, n=2000))
    pipe = geo.instance(1, "pipe", geo.pipe(rng, [0, 0, 1.5], [0, 1.5, 1.5], R))
    res = reason([wall, pipe], site=SiteContext(floor_z=0.0, ceiling_z=3.0))
    assert [e for e in res.graph.edges if e.source == 1 or e.target == 1] == []
    assert all(e.status in ("pending", "unexplained", "explained") for e in res.ends if e.instance_id == 1)
    assert sum(e.status == "unexplained" for e in res.ends) == 2


def test_door_in_wall_and_partitions_side_by_side_are_adjacent(rng, geo):
    wall_pts = geo.rect(rng, [0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 3.0, 1.5, n=4000)
    hole = (np.abs(wall_pts[:, 0] - 1.0) < 0.45) & (wall_pts[:, 2] < 2.1)
    wall = geo.instance(10, "wall", wall_pts[~hole])
    door = geo.instance(11, "door", geo.rect(rng, [1.0, 2.03, 1.05], [1, 0, 0], [0, 0, 1], 0.44, 1.04, n=800))
    p1 = geo.instance(20, "partition", geo.rect(rng, [-1.0, 0.5, 1.0], [0, 1, 0], [0, 0, 1], 0.7, 0.9, n=800))
    p2 = geo.instance(21, "partition", geo.rect(rng, [-1.0 + 0.7, 1.25, 1.0], [1, 0, 0], [0, 0, 1], 0.7, 0.9, n=800))
    res = reason([wall, door, p1, p2])
    adj = {frozenset((e.source, e.target)): e for e in edges_of(res, "adjacent")}
    door_wall = adj[frozenset((10, 11))]
    assert door_wall.evidence["kind"] == "in" and door_wall.evidence["host"] == 10
    parts = adj[frozenset((20, 21))]
    assert parts.evidence["angle_deg"] == pytest.approx(90, abs=3)
    assert parts.evidence["distance_m"] <= 0.1


def test_light_on_ceiling_is_attached(rng, geo):
    ceiling = geo.instance(1, "ceiling", geo.rect(rng, [0, 0, 3.0], [1, 0, 0], [0, 1, 0], 2.0, 2.0, n=3000))
    light = geo.instance(2, "light", geo.rect(rng, [0.5, 0.5, 2.98], [1, 0, 0], [0, 1, 0], 0.3, 0.3, n=300))
    basin = geo.instance(3, "basin", geo.blob(rng, [0.0, 0.0, 0.9], 0.2))
    res = reason([ceiling, light, basin])
    [edge] = edges_of(res, "attached_to")
    assert (edge.source, edge.target) == (2, 1) and edge.evidence["gap_m"] < 0.03


def test_label_roles_match_words_at_the_end():
    s = ReasonerSettings()
    assert matches("Water Pipe", s.pipe_labels) and role_of("water pipe", s) == "pipe"
    assert role_of("concrete wall", s) == "surface" and role_of("sprinkler", s) == "terminal"
    assert role_of("light", s) == "device" and role_of("pipeline", s) == "other"


def test_a_primitive_fit_that_fails_on_its_points_falls_back_to_a_box_and_says_so(rng, geo, monkeypatch):
    import asbuilt.reasoner.graph as graph

    def broken(*a, **k):
        raise ValueError("zero-size array")

    monkeypatch.setattr(graph, "fit_plane", broken)
    door = geo.instance(11, "door", geo.rect(rng, [1.0, 2.03, 1.05], [1, 0, 0], [0, 0, 1], 0.44, 1.04, n=800))
    res = reason([door])
    (fit,) = [s for s in res.steps if s.check == "primitive_fit" and s.subject == "door 11"]
    assert "fell back to an oriented box" in fit.reason and "zero-size array" in fit.reason
