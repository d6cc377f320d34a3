"""Each branch of the plausibility chain: continuity, boundary, structural, missing terminal, truncation,
ambiguity (focus / orbit), VLM answers fed back, and thresholds read from the settings."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.messages.reasoner import InstanceView, ReasonRequest, SiteContext
from asbuilt.reasoner.plausibility import project
from asbuilt.reasoner.service import Reasoner
from asbuilt.reasoner.settings import ReasonerSettings

R = 0.03
SITE = SiteContext(floor_z=0.0, ceiling_z=3.0)


def reason(instances, settings=None, **kw):
    return Reasoner(settings or ReasonerSettings()).reason(ReasonRequest(instances=instances, site=SITE, **kw))


def end_of(result, pipe, near):
    """The PipeEnd of `pipe` nearest the point `near`."""
    ends = [e for e in result.ends if e.instance_id == pipe]
    return min(ends, key=lambda e: np.linalg.norm(np.subtract(e.point, near)))


def chain_steps(result, pipe, end):
    subject = f"pipe {pipe} end {end}"
    return [(s.check, s.result) for s in result.steps if s.subject == subject]


@pytest.fixture
def gap_pair(rng, geo):
    """Two in-line pipes with a 0.3 m gap (too far for a joint, close enough to be a continuity candidate),
    seen by one camera that holds both."""
    a = geo.pipe(rng, [0.0, 0, 2.5], [1.0, 0, 2.5], R)
    b = geo.pipe(rng, [1.3, 0, 2.5], [2.3, 0, 2.5], R)
    cam = geo.look_at([1.15, -3.0, 2.0], [1.15, 0, 2.5])
    insts = [geo.instance(1, "pipe", a, views=[geo.view_of(cam, 0, a)]),
             geo.instance(2, "pipe", b, views=[geo.view_of(cam, 0, b)])]
    return insts, [cam]


def test_continuity_candidate_asks_the_vlm_and_waits(gap_pair):
    insts, cams = gap_pair
    res = reason(insts, cameras=cams)
    a_end = end_of(res, 1, [1.0, 0, 2.5])
    assert a_end.status == "pending"
    [q] = [q for q in res.questions if q.check == "continuity"]
    assert q.instance_ids == [1, 2] or q.instance_ids == [2, 1]
    assert "connect to pipe" in q.question and q.evidence["gap_m"] == pytest.approx(0.3, abs=0.03)
    assert np.allclose(q.point, [1.15, 0, 2.5], atol=0.03)
    u, v, _ = project(cams[0], np.array(q.point))
    x0, y0, x1, y1 = q.region
    assert q.view_id == 0 and x0 <= u <= x1 and y0 <= v <= y1
    assert end_of(res, 2, [1.3, 0, 2.5]).status == "pending"
    assert not res.consistent
    assert all(h.end is None or (h.instance_id, h.end) != (1, a_end.end) for h in res.hypotheses)
    assert chain_steps(res, 1, a_end.end)[-1] == ("continuity", "pending")


def test_confirmed_continuity_adds_a_verified_connection(gap_pair):
    insts, cams = gap_pair
    qid = next(q.id for q in reason(insts, cameras=cams).questions if q.check == "continuity")
    res = reason(insts, cameras=cams, verified={qid: True})
    [edge] = [e for e in res.graph.edges if e.relation == "connects"]
    assert edge.evidence["verified"] is True and edge.evidence["question_id"] == qid
    assert end_of(res, 1, [1.0, 0, 2.5]).status == "connected"
    assert end_of(res, 2, [1.3, 0, 2.5]).status == "connected"
    assert not any(q.id == qid for q in res.questions)


def test_rejected_continuity_runs_on_to_the_missing_terminal_hypothesis(gap_pair):
    insts, cams = gap_pair
    qid = next(q.id for q in reason(insts, cameras=cams).questions if q.check == "continuity")
    res = reason(insts, cameras=cams, verified={qid: False})
    a_end = end_of(res, 1, [1.0, 0, 2.5])
    assert a_end.status == "unexplained"
    assert chain_steps(res, 1, a_end.end) == [("dangling", "positive"), ("continuity", "negative"),
                                              ("boundary", "negative"), ("structural", "negative"),
                                              ("hypothesis", "positive")]


def test_all_checks_negative_give_missing_terminal_and_focus(rng, geo):
    pts = geo.pipe(rng, [1.0, 1.0, 2.98], [1.0, 1.0, 2.2], R)
    cam = geo.look_at([1.0, -2.0, 2.0], [1.0, 1.0, 2.5])
    res = reason([geo.instance(3, "pipe", pts, views=[geo.view_of(cam, 0, pts)])], cameras=[cam])
    low = end_of(res, 3, [1.0, 1.0, 2.2])
    assert low.status == "unexplained" and not low.review
    assert end_of(res, 3, [1.0, 1.0, 2.98]).status == "terminated"
    [h] = res.hypotheses
    assert h.kind == "missing_terminal" and h.status == "open" and h.instance_id == 3
    assert "missing terminal device" in h.text and "pipe 3" in h.text and "(1.00, 1.00, 2.20)" in h.text
    [op] = [o for o in res.operations if o.kind == "focus"]
    assert op.target_key == f"end:3:{low.end}" and op.priority == 0
    assert np.linalg.norm(np.subtract(op.target, [1.0, 1.0, 2.2])) < 0.1 and op.target[2] < 2.2
    assert op.radius_m >= ReasonerSettings().focus_min_radius_m
    [q] = [q for q in res.questions if q.check == "terminal"]
    assert q.after_operation == op.id and q.id == h.question_id
    assert not res.consistent and res.confident


@pytest.mark.parametrize("answer, status, hyp, review", [(True, "explained", "confirmed", False),
                                                         (False, "unexplained", "rejected", True)])
def test_terminal_answer_concludes_the_hypothesis(rng, geo, answer, status, hyp, review):
    inst = geo.instance(3, "pipe", geo.pipe(rng, [1.0, 1.0, 2.98], [1.0, 1.0, 2.2], R))
    first = reason([inst])
    qid = first.hypotheses[0].question_id
    res = reason([inst], verified={qid: answer})
    end = end_of(res, 3, [1.0, 1.0, 2.2])
    assert (end.status, end.review, res.hypotheses[0].status) == (status, review, hyp)
    assert not [o for o in res.operations if o.kind == "focus"]
    assert res.consistent is answer


def test_end_leaving_the_view_is_explained_and_followed_by_a_pan(rng, geo):
    pts = geo.pipe(rng, [0.5, 0, 2.5], [4.0, 0, 2.5], R)
    cam = geo.look_at([1.0, -3.0, 2.5], [1.0, 0, 2.5])
    view = geo.view_of(cam, 0, pts)
    assert view.touches_border
    res = reason([geo.instance(1, "pipe", pts, views=[view])], cameras=[cam])
    far = end_of(res, 1, [4.0, 0, 2.5])
    assert far.status == "explained" and "leaves view 0" in far.explanation
    [pan] = [o for o in res.operations if o.kind == "pan"]
    assert pan.target_key == f"end:1:{far.end}" and np.allclose(pan.direction, [1, 0, 0], atol=0.02)
    assert pan.distance_m == pytest.approx(0.5 * 640 * 3.0 / 500, rel=0.05)
    near = end_of(res, 1, [0.5, 0, 2.5])
    assert near.status == "unexplained"
    assert ("boundary", "negative") in chain_steps(res, 1, near.end)


def test_end_seen_inside_another_view_is_not_a_boundary(rng, geo):
    pts = geo.pipe(rng, [0.5, 0, 2.5], [4.0, 0, 2.5], R)
    near_cam = geo.look_at([1.0, -3.0, 2.5], [1.0, 0, 2.5])
    far_cam = geo.look_at([3.5, -3.0, 2.5], [3.5, 0, 2.5])
    views = [geo.view_of(near_cam, 0, pts), geo.view_of(far_cam, 1, pts)]
    res = reason([geo.instance(1, "pipe", pts, views=views)], cameras=[near_cam, far_cam])
    far = end_of(res, 1, [4.0, 0, 2.5])
    assert far.status == "unexplained"
    [step] = [s for s in res.steps if s.check == "boundary" and s.subject == f"pipe 1 end {far.end}"]
    assert step.result == "negative" and "inside view(s) [1]" in step.reason


def test_end_at_the_target_block_face_is_explained(rng, geo):
    inst = geo.instance(1, "pipe", geo.pipe(rng, [0.5, 0, 2.5], [2.0, 0, 2.5], R))
    site = SiteContext(floor_z=0.0, ceiling_z=3.0, block_min=(0, -1, 0), block_max=(2.0, 1, 3))
    res = Reasoner().reason(ReasonRequest(instances=[inst], site=site))
    assert end_of(res, 1, [2.0, 0, 2.5]).explanation == "leaves the target block"
    assert end_of(res, 1, [0.5, 0, 2.5]).status == "unexplained"


def test_end_near_a_wall_asks_structurally_and_the_answer_explains_it(rng, geo):
    wall = geo.instance(10, "wall", geo.rect(rng, [0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 2.0, 1.5, n=2500))
    pipe = geo.instance(1, "pipe", geo.pipe(rng, [0.3, 0.5, 2.0], [0.3, 1.8, 2.0], R))
    res = reason([wall, pipe])
    end = end_of(res, 1, [0.3, 1.8, 2.0])
    assert end.status == "pending"
    [q] = [q for q in res.questions if q.check == "structural"]
    assert q.instance_ids == [1, 10] and "wall 10" in q.question
    assert q.evidence["distance_m"] == pytest.approx(0.2, abs=0.03)
    res2 = reason([wall, pipe], verified={q.id: True})
    assert end_of(res2, 1, [0.3, 1.8, 2.0]).status == "terminated"
    [edge] = [e for e in res2.graph.edges if e.relation == "terminates_at"]
    assert edge.target == 10 and edge.evidence["verified"] is True


def test_truncated_wall_mask_pans_along_the_wall(rng, geo):
    pts = geo.rect(rng, [1.5, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 3.0, 1.2, n=3000)
    cam = geo.look_at([0.0, -1.0, 1.5], [0.0, 2.0, 1.5])
    view = geo.view_of(cam, 0, pts)
    assert view.touches_border
    res = reason([geo.instance(7, "wall", pts, views=[view])], cameras=[cam])
    [pan] = res.operations
    assert pan.kind == "pan" and pan.target_key == "instance:7" and pan.view_id == 0
    assert np.allclose(pan.direction, [1, 0, 0], atol=0.05)
    assert any(s.check == "truncation" and s.result == "positive" for s in res.steps)


def test_low_score_small_object_gets_a_focus(rng, geo):
    valve = geo.instance(4, "valve", geo.blob(rng, [1, 1, 1], 0.05), score=0.5)
    res = reason([valve])
    [amb] = res.ambiguous
    assert amb.instance_id == 4 and amb.action == "focus" and "mask score 0.50 < 0.70" in amb.reasons[0]
    [op] = res.operations
    assert op.kind == "focus" and np.allclose(op.target, [1, 1, 1], atol=0.02) and not res.confident


def test_low_probability_partly_covered_wall_gets_an_orbit(rng, geo):
    pts = geo.rect(rng, [0, 2.0, 1.5], [1, 0, 0], [0, 0, 1], 2.0, 1.5, n=4000)
    shadow = (pts[:, 0] > -1.0) & (pts[:, 0] < 1.2)
    res = reason([geo.instance(8, "wall", pts[~shadow], prob=0.6)])
    [amb] = res.ambiguous
    assert amb.action == "orbit" and "label probability 0.60 < 0.90" in amb.reasons
    [op] = res.operations
    assert op.kind == "orbit" and op.direction == (0.0, 0.0, 1.0) and op.angle_deg > 0


def test_confident_instances_are_not_ambiguous(rng, geo):
    res = reason([geo.instance(4, "valve", geo.blob(rng, [1, 1, 1], 0.05), score=0.7, prob=0.9)])
    assert res.ambiguous == [] and res.confident and res.operations == []


def test_thresholds_come_from_the_settings(rng, geo, monkeypatch):
    valve = geo.instance(4, "valve", geo.blob(rng, [1, 1, 1], 0.05), score=0.5, prob=0.85)
    assert reason([valve], ReasonerSettings()).ambiguous
    monkeypatch.setenv("ASBUILT_REASONER_MASK_SCORE_MIN", "0.4")
    monkeypatch.setenv("ASBUILT_REASONER_LABEL_PROB_MIN", "0.8")
    assert reason([valve], ReasonerSettings()).ambiguous == []
    monkeypatch.setenv("ASBUILT_REASONER_LABEL_PROB_MIN", "0.86")
    [amb] = reason([valve], ReasonerSettings()).ambiguous
    assert amb.reasons == ["label probability 0.85 < 0.86"]


def test_bad_requests_are_refused_with_the_problem_named(geo):
    with pytest.raises(ValueError, match=r"points must be \(M, 3\)"):
        geo.instance(1, "pipe", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        geo.instance(1, "pipe", np.full((4, 3), np.nan))
    inst = geo.instance(1, "pipe", np.zeros((0, 3)))
    with pytest.raises(ValueError, match="repeated: \\[1\\]"):
        ReasonRequest(instances=[inst, inst])
    with pytest.raises(ValueError, match="names view 0 but only 0 cameras"):
        ReasonRequest(instances=[geo.instance(1, "pipe", np.zeros((0, 3)),
                                              views=[InstanceView(view_id=0, mask_score=0.9, bbox=(0, 0, 1, 1))])])
