"""Plausibility analysis: ambiguity, dangling-end verification chain, truncation, and the operations they need."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asbuilt.core.messages.camera import Camera
from asbuilt.core.messages.graph import GraphEdge
from asbuilt.core.messages.reasoner import (
    Ambiguity,
    CheckStep,
    Hypothesis,
    InstanceView,
    Operation,
    PipeEnd,
    SiteContext,
    VerifyQuestion,
)

from .graph import (
    Element,
    closest_between_lines,
    connect_tolerance,
    end_edges,
    fmt,
    line_angle_deg,
    r4,
    site_planes,
    terminates,
    v4,
)
from .primitives import Cylinder, Plane
from .settings import ReasonerSettings

END_RELATIONS = ("connects", "terminates_at", "ends_with")


def project(cam: Camera, p: np.ndarray) -> tuple[float, float, float]:
    """Pixel (u, v) and depth z (m, along the optical axis) of world point p (3,) in `cam`."""
    q = cam.world_to_camera_array @ np.append(np.asarray(p, dtype=np.float64), 1.0)
    z = float(q[2])
    if z <= 1e-9:
        return float("nan"), float("nan"), z
    uvw = cam.K_array @ q[:3]
    return float(uvw[0] / z), float(uvw[1] / z), z


def in_frame(cam: Camera, u: float, v: float, z: float, border: float) -> bool:
    """Whether a projection lies in front of the camera and at least `border` px inside the frame."""
    return z > 0 and border <= u < cam.width - border and border <= v < cam.height - border


def border_sides(view: InstanceView, cam: Camera, border: int) -> list[str]:
    """Frame edges ('left', 'right', 'top', 'bottom') that the mask's bbox reaches."""
    x0, y0, x1, y1 = view.bbox
    sides = []
    if x0 <= border:
        sides.append("left")
    if x1 >= cam.width - border:
        sides.append("right")
    if y0 <= border:
        sides.append("top")
    if y1 >= cam.height - border:
        sides.append("bottom")
    return sides


SIDE_VECTORS = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "top": (0.0, -1.0), "bottom": (0.0, 1.0)}


@dataclass
class Chain:
    """Mutable state of one plausibility pass; lists end up in the ReasonResult."""

    s: ReasonerSettings
    cameras: list[Camera]
    site: SiteContext
    verified: dict[str, bool]
    elements: list[Element]
    edges: list[GraphEdge]
    steps: list[CheckStep]
    ends: list[PipeEnd] = field(default_factory=list)
    ambiguous: list[Ambiguity] = field(default_factory=list)
    questions: list[VerifyQuestion] = field(default_factory=list)
    hypotheses: list[Hypothesis] = field(default_factory=list)
    operations: list[Operation] = field(default_factory=list)

    def step(self, check: str, subject: str, result: str, reason: str, **inputs: Any) -> None:
        """Record one human-readable check."""
        self.steps.append(
            CheckStep(check=check, subject=subject, inputs=inputs, result=result, reason=reason)  # type: ignore[arg-type]
        )

    def add_operation(self, op: Operation) -> None:
        """Add an operation unless one with the same id exists."""
        if all(o.id != op.id for o in self.operations):
            self.operations.append(op)

    def ask(self, q: VerifyQuestion) -> None:
        """List a question unless it is already listed."""
        if all(x.id != q.id for x in self.questions):
            self.questions.append(q)

    def best_view(
        self, point: np.ndarray, radius: float, e: Element | None
    ) -> tuple[int | None, tuple[int, int, int, int] | None]:
        """The view (preferring those where `e` was segmented) in which `point` projects nearest the image centre,
        and a square pixel region covering a sphere of `radius` m around it."""
        seen = {v.view_id for v in e.inst.views} if e is not None else set()
        best: tuple[float, int, tuple[int, int, int, int]] | None = None
        for k, cam in enumerate(self.cameras):
            u, v, z = project(cam, point)
            if not in_frame(cam, u, v, z, 0):
                continue
            off = np.hypot((u - cam.width / 2) / cam.width, (v - cam.height / 2) / cam.height)
            score = off + (0.0 if k in seen else 1.0)
            half = max(self.s.question_min_px / 2, cam.K_array[0, 0] * radius / z)
            region = (max(0, int(u - half)), max(0, int(v - half)), min(cam.width, int(np.ceil(u + half))),
                      min(cam.height, int(np.ceil(v + half))))
            if best is None or score < best[0]:
                best = (score, k, region)
        return (best[1], best[2]) if best is not None else (None, None)


def run_chain(chain: Chain) -> None:
    """The whole plausibility pass: ambiguity, truncation, then every pipe end through the verification chain."""
    for e in chain.elements:
        _ambiguity(chain, e)
    for e in chain.elements:
        if e.role == "pipe" and isinstance(e.primitive, Cylinder):
            for end in (0, 1):
                _pipe_end(chain, e, end)
    for e in chain.elements:
        _truncation(chain, e)


def _ambiguity(chain: Chain, e: Element) -> None:
    s = chain.s
    subject = f"{e.label} {e.id}"
    reasons = []
    if e.inst.mask_score < s.mask_score_min:
        reasons.append(f"mask score {e.inst.mask_score:.2f} < {s.mask_score_min:.2f}")
    if e.inst.label_probability < s.label_prob_min:
        reasons.append(f"label probability {e.inst.label_probability:.2f} < {s.label_prob_min:.2f}")
    inputs = {"mask_score": r4(e.inst.mask_score), "label_probability": r4(e.inst.label_probability),
              "mask_score_min": s.mask_score_min, "label_prob_min": s.label_prob_min}
    if not reasons:
        chain.step("ambiguity", subject, "negative", "mask score and label probability meet their thresholds", **inputs)
        return
    prim = e.primitive
    coverage = getattr(prim, "coverage", None)
    occluded = coverage is not None and coverage < s.occlusion_coverage_max
    size = prim.size if prim is not None else 0.0
    action = "orbit" if occluded else "focus"
    if occluded:
        kind = prim.kind  # type: ignore[union-attr]
        why = f"point coverage {coverage:.2f} of its {kind} is below {s.occlusion_coverage_max:.2f}: suspected occlusion"
    elif size and size < s.small_object_m:
        why = f"small object ({size:.2f} m < {s.small_object_m:.2f} m): look closer"
    else:
        why = "indistinct: look closer"
    chain.ambiguous.append(Ambiguity(instance_id=e.id, reasons=reasons, action=action))  # type: ignore[arg-type]
    chain.step("ambiguity", subject, "positive", "; ".join(reasons) + f" ⇒ {action} ({why})",
               **inputs, coverage=None if coverage is None else r4(coverage), size_m=r4(size))
    if prim is None:
        chain.step("operation", subject, "skipped", "no scan points: no 3D target for a camera operation")
        return
    radius = max(s.focus_min_radius_m, 0.6 * size)
    view = next((v.view_id for v in e.inst.views), None)
    if occluded:
        op = Operation(id=f"orbit:instance:{e.id}", kind="orbit", target_key=f"instance:{e.id}", instance_id=e.id,
                       target=tuple(v4(e.centroid)), radius_m=radius, direction=(0.0, 0.0, 1.0),
                       angle_deg=s.orbit_step_deg, view_id=view, priority=2,
                       reason=f"{subject} is ambiguous ({'; '.join(reasons)}) and {why}; orbit its centroid")
    else:
        op = Operation(id=f"focus:instance:{e.id}", kind="focus", target_key=f"instance:{e.id}", instance_id=e.id,
                       target=tuple(v4(e.centroid)), radius_m=radius, view_id=view, priority=2,
                       reason=f"{subject} is ambiguous ({'; '.join(reasons)}); {why}")
    chain.add_operation(op)


def _pipe_end(chain: Chain, e: Element, end: int) -> None:
    c = e.primitive
    assert isinstance(c, Cylinder)
    p, out = c.endpoint(end), c.outward(end)
    subject = f"{e.label} {e.id} end {end}"
    common = {"instance_id": e.id, "end": end, "point": tuple(v4(p)), "direction": tuple(v4(out))}
    existing = end_edges(chain.edges, e.id, end, END_RELATIONS)
    if existing:
        rel = existing[0].relation
        status = {"connects": "connected", "terminates_at": "terminated", "ends_with": "capped"}[rel]
        other = existing[0].target if existing[0].source == e.id else existing[0].source
        chain.ends.append(PipeEnd(**common, status=status, explanation=f"{rel} {other}"))  # type: ignore[arg-type]
        chain.step("dangling", subject, "negative", f"end at {fmt(p)} has {rel} edge(s) to {other}",
                   relations=[x.relation for x in existing])
        return
    chain.step("dangling", subject, "positive", f"end at {fmt(p)} has none of connects / terminates_at / ends_with",
               point=v4(p))

    verdict = _continuity(chain, e, end)
    if verdict is not None:
        chain.ends.append(PipeEnd(**common, status=verdict[0], explanation=verdict[1]))  # type: ignore[arg-type]
        return
    verdict = _boundary(chain, e, end)
    if verdict is not None:
        chain.ends.append(PipeEnd(**common, status=verdict[0], explanation=verdict[1]))  # type: ignore[arg-type]
        return
    verdict = _structural(chain, e, end)
    if verdict is not None:
        chain.ends.append(PipeEnd(**common, status=verdict[0], explanation=verdict[1]))  # type: ignore[arg-type]
        return
    status, explanation, review = _missing_terminal(chain, e, end)
    chain.ends.append(
        PipeEnd(**common, status=status, explanation=explanation, review=review)  # type: ignore[arg-type]
    )


def continuity_candidates(chain: Chain, e: Element, end: int) -> list[dict[str, Any]]:
    """Other pipes whose end or axis lies in line with this end's outward direction within the gap tolerance,
    nearest first: dicts with pipe, kind (end_to_end | end_to_axis), target_end, gap_m, angle_deg, joint."""
    s = chain.s
    c = e.primitive
    assert isinstance(c, Cylinder)
    p, out = c.endpoint(end), c.outward(end)
    found: list[dict[str, Any]] = []
    for b in chain.elements:
        cb = b.primitive
        if b.id == e.id or b.role != "pipe" or not isinstance(cb, Cylinder):
            continue
        best: dict[str, Any] | None = None
        for eb in (0, 1):
            q = cb.endpoint(eb)
            gap = float(np.linalg.norm(q - p))
            if gap > s.continuity_gap_m:
                continue
            ang = 0.0 if gap < 1e-9 else float(np.degrees(np.arccos(np.clip((q - p) @ out / gap, -1.0, 1.0))))
            if ang <= s.continuity_angle_deg or gap <= connect_tolerance(c.radius, cb.radius, s):
                cand = {"pipe": b.id, "kind": "end_to_end", "target_end": eb, "gap_m": gap, "angle_deg": ang,
                        "joint": (p + q) / 2, "axis_angle_deg": line_angle_deg(c.axis, cb.axis)}
                if best is None or gap < best["gap_m"]:
                    best = cand
        b_dir = cb.end - cb.start
        length = float(np.linalg.norm(b_dir))
        if length > 0 and line_angle_deg(out, b_dir / length) > 10.0:
            sol = closest_between_lines(p, out, cb.start, b_dir / length, parallel_eps=1e-9)
            if sol is not None:
                t_ray, t_b = sol
                q_ray, q_b = p + t_ray * out, cb.start + t_b * b_dir / length
                miss = float(np.linalg.norm(q_ray - q_b))
                if (0.0 <= t_ray <= s.continuity_gap_m and 0.0 <= t_b <= length
                        and miss <= c.radius + cb.radius + s.connect_abs_m):
                    gap = max(0.0, t_ray - cb.radius)
                    cand = {"pipe": b.id, "kind": "end_to_axis", "target_end": None, "gap_m": gap, "angle_deg": 0.0,
                            "joint": q_b, "axis_angle_deg": line_angle_deg(c.axis, cb.axis), "miss_m": miss}
                    if best is None or gap < best["gap_m"]:
                        best = cand
        if best is not None:
            found.append(best)
    found.sort(key=lambda d: d["gap_m"])
    return found[: s.continuity_max_candidates]

def _continuity_qid(a: int, ea: int, cand: dict[str, Any]) -> str:
    if cand["kind"] == "end_to_end":
        x, y = sorted([(a, ea), (cand["pipe"], cand["target_end"])])
        return f"continuity:{x[0]}.{x[1]}-{y[0]}.{y[1]}"
    return f"continuity:{a}.{ea}-{cand['pipe']}"


def _continuity(chain: Chain, e: Element, end: int) -> tuple[str, str] | None:
    subject = f"{e.label} {e.id} end {end}"
    c = e.primitive
    assert isinstance(c, Cylinder)
    cands = continuity_candidates(chain, e, end)
    if not cands:
        chain.step("continuity", subject, "negative",
                   f"no other pipe end or axis in line within {chain.s.continuity_gap_m:.2f} m",
                   gap_tolerance_m=chain.s.continuity_gap_m, angle_tolerance_deg=chain.s.continuity_angle_deg)
        return None
    pending, rejected = [], []
    for cand in cands:
        qid = _continuity_qid(e.id, end, cand)
        joint = cand["joint"]
        evidence = {"kind": cand["kind"], "gap_m": r4(cand["gap_m"]), "angle_deg": r4(cand["angle_deg"]),
                    "axis_angle_deg": r4(cand["axis_angle_deg"]), "joint": v4(joint), "source_end": end,
                    "target_end": cand["target_end"]}
        answer = chain.verified.get(qid)
        if answer is True:
            chain.edges.append(GraphEdge(source=e.id, target=cand["pipe"], relation="connects",
                                         evidence={**evidence, "verified": True, "question_id": qid}))
            chain.step("continuity", subject, "positive",
                       f"pipe {cand['pipe']} is {cand['gap_m']:.2f} m away in line; the VLM confirmed the connection "
                       f"at {fmt(joint)}", question_id=qid, **evidence)
            return "connected", f"connects {cand['pipe']} (verified, {qid})"
        if answer is False:
            rejected.append((cand, qid))
            continue
        view, region = chain.best_view(joint, max(cand["gap_m"] / 2 + c.radius, 0.1), e)
        chain.ask(VerifyQuestion(
            id=qid, check="continuity", question=f"Does pipe {e.id} connect to pipe {cand['pipe']} at {fmt(joint)} "
            "in this image?", instance_ids=[e.id, cand["pipe"]], point=tuple(v4(joint)), view_id=view, region=region,
            evidence=evidence))
        pending.append((cand, qid))
    if pending:
        names = ", ".join(f"pipe {cd['pipe']} ({cd['gap_m']:.2f} m, {cd['kind']})" for cd, _ in pending)
        chain.step("continuity", subject, "pending", f"geometric candidate(s) {names}; waiting for the VLM to verify",
                   question_ids=[q for _, q in pending], rejected=[q for _, q in rejected])
        return "pending", "continuity candidate(s) wait for verification: " + ", ".join(q for _, q in pending)
    chain.step("continuity", subject, "negative",
               "the VLM rejected every candidate: " + ", ".join(f"pipe {cd['pipe']}" for cd, _ in rejected),
               question_ids=[q for _, q in rejected])
    return None


def _boundary(chain: Chain, e: Element, end: int) -> tuple[str, str] | None:
    s = chain.s
    c = e.primitive
    assert isinstance(c, Cylinder)
    p, out = c.endpoint(end), c.outward(end)
    subject = f"{e.label} {e.id} end {end}"
    looked = []
    for view in e.inst.views:
        cam = chain.cameras[view.view_id]
        u, v, z = project(cam, p)
        inside = in_frame(cam, u, v, z, s.border_px)
        looked.append({"view": view.view_id, "u": None if z <= 0 else r4(u), "v": None if z <= 0 else r4(v),
                       "depth_m": r4(z), "inside": inside, "mask_touches_border": view.touches_border})
    seen_inside = [x["view"] for x in looked if x["inside"]]
    leaving = [x for x in looked if x["mask_touches_border"] and not x["inside"]]
    if leaving and not seen_inside:
        first = leaving[0]
        cam = chain.cameras[first["view"]]
        where = ("behind the camera" if first["depth_m"] <= 0
                 else f"at pixel ({first['u']:.0f}, {first['v']:.0f}), outside or on the border")
        chain.step("boundary", subject, "positive",
                   f"the end projects {where} of view {first['view']} ({cam.width}x{cam.height}) where the pipe mask "
                   "touches the frame edge, and no view shows it inside the frame: the pipe leaves the view",
                   projections=looked)
        _pan(chain, e, f"end:{e.id}:{end}", p, out, first["view"], priority=1,
             reason=f"pipe {e.id} leaves view {first['view']} at end {end}; follow it")
        return "explained", f"leaves view {first['view']}"
    if chain.site.block_min is not None:
        lo, hi = np.asarray(chain.site.block_min), np.asarray(chain.site.block_max)
        m = s.block_margin_m + c.radius
        at_face = (p <= lo + m) & (out < -0.3) | (p >= hi - m) & (out > 0.3)
        if at_face.any():
            chain.step("boundary", subject, "positive",
                       f"the end at {fmt(p)} reaches the target block's face on axis {'xyz'[int(np.argmax(at_face))]} "
                       "heading outward: the pipe leaves the target block", block_min=v4(lo), block_max=v4(hi),
                       projections=looked)
            return "explained", "leaves the target block"
    if seen_inside:
        why = f"the end projects inside view(s) {seen_inside}: it was observed, not cut off by the frame"
    elif looked:
        why = "no view in which the end falls outside the frame has a mask touching the frame edge"
    else:
        why = "no view of this pipe is recorded"
    chain.step("boundary", subject, "negative", why, projections=looked)
    return None


def _structural(chain: Chain, e: Element, end: int) -> tuple[str, str] | None:
    s = chain.s
    c = e.primitive
    assert isinstance(c, Cylinder)
    p = c.endpoint(end)
    subject = f"{e.label} {e.id} end {end}"
    tol = s.structural_gap_m + c.radius
    cands: list[tuple[int, str, dict[str, Any]]] = []
    for w in chain.elements:
        if w.role == "surface" and isinstance(w.primitive, Plane):
            ev = terminates(c, end, w.primitive, s, tol=tol)
            if ev is not None:
                cands.append((w.id, w.label, ev))
    if not cands:
        for sp in site_planes(chain.site):
            ev = terminates(c, end, sp.plane, s, tol=tol)
            if ev is not None:
                cands.append((-1, sp.name, ev))
    if not cands:
        chain.step("structural", subject, "negative",
                   f"no wall, ceiling or floor surface within {tol:.2f} m of the end at {fmt(p)} "
                   "that the pipe runs into",
                   tolerance_m=r4(tol))
        return None
    cands.sort(key=lambda t: t[2]["distance_m"])
    pending, rejected = [], []
    for wid, wlabel, ev in cands:
        name = f"{wlabel} {wid}" if wid >= 0 else wlabel.replace("site_", "the ")
        qid = f"structural:{e.id}.{end}-{wid if wid >= 0 else wlabel}"
        answer = chain.verified.get(qid)
        if answer is True:
            chain.edges.append(GraphEdge(source=e.id, target=wid, relation="terminates_at",
                                         evidence={**ev, "surface": wlabel, "verified": True, "question_id": qid}))
            chain.step("structural", subject, "positive",
                       f"the end is {ev['distance_m']:.2f} m from {name}; the VLM confirmed it enters the surface",
                       question_id=qid, **ev)
            return "terminated", f"terminates_at {name} (verified, {qid})"
        if answer is False:
            rejected.append(qid)
            continue
        view, region = chain.best_view(p, max(3 * c.radius, 0.1), e)
        chain.ask(VerifyQuestion(
            id=qid, check="structural", question=f"Does pipe {e.id} end in the surface of {name} at {fmt(p)} in this "
            "image?", instance_ids=[e.id] + ([wid] if wid >= 0 else []), point=tuple(v4(p)), view_id=view,
            region=region, evidence={**ev, "surface": wlabel}))
        pending.append(qid)
    if pending:
        chain.step("structural", subject, "pending", "surface candidate(s) near the end; waiting for the VLM to verify",
                   question_ids=pending, rejected=rejected)
        return "pending", "structural candidate(s) wait for verification: " + ", ".join(pending)
    chain.step("structural", subject, "negative", "the VLM rejected every surface candidate", question_ids=rejected)
    return None


def _missing_terminal(chain: Chain, e: Element, end: int) -> tuple[str, str, bool]:
    s = chain.s
    c = e.primitive
    assert isinstance(c, Cylinder)
    p, out = c.endpoint(end), c.outward(end)
    subject = f"{e.label} {e.id} end {end}"
    hid, qid = f"missing_terminal:{e.id}.{end}", f"terminal:{e.id}.{end}"
    text = f"missing terminal device (likely sprinkler head / cap) at the end of pipe {e.id} at {fmt(p)}"
    target = p + out * 2 * c.radius
    radius = max(s.focus_min_radius_m, 4 * c.radius)
    evidence = {"end": end, "point": v4(p), "direction": v4(out), "radius_m": r4(c.radius),
                "checks": ["continuity", "boundary", "structural"]}
    answer = chain.verified.get(qid)
    status = "open" if answer is None else ("confirmed" if answer else "rejected")
    chain.hypotheses.append(Hypothesis(  # type: ignore[arg-type]
        id=hid, kind="missing_terminal", instance_id=e.id, end=end, point=tuple(v4(p)), text=text, status=status,
        question_id=qid, evidence=evidence))
    if answer is True:
        chain.step("hypothesis", subject, "positive", f"{text}: the VLM confirmed a terminal device there",
                   question_id=qid)
        return "explained", f"terminal device confirmed by the VLM ({qid}), not yet segmented", False
    if answer is False:
        chain.step("hypothesis", subject, "negative",
                   f"{text}: the VLM saw no terminal device; the end stays unexplained and goes to human review",
                   question_id=qid)
        return "unexplained", "no connection, boundary, surface or terminal device found", True
    op_id = f"focus:end:{e.id}:{end}"
    chain.add_operation(Operation(id=op_id, kind="focus", target_key=f"end:{e.id}:{end}", instance_id=e.id,
                                  target=tuple(v4(target)), radius_m=radius, direction=tuple(v4(out)),
                                  view_id=next((v.view_id for v in e.inst.views), None), priority=0,
                                  reason=f"zoom in on the end point of pipe {e.id} to verify the potential missing "
                                  "terminal component"))
    chain.ask(VerifyQuestion(
        id=qid, check="terminal", question=f"Is there a terminal device (sprinkler head, cap or valve) at the end of "
        f"pipe {e.id} at {fmt(p)} in this image?", instance_ids=[e.id], point=tuple(v4(p)), after_operation=op_id,
        evidence=evidence))
    chain.step("hypothesis", subject, "positive",
               f"continuity, boundary and structural checks are negative ⇒ {text} ⇒ focus on {fmt(target)} "
               f"(radius {radius:.2f} m)", hypothesis_id=hid, operation_id=op_id)
    return "unexplained", text, False


def _pan(chain: Chain, e: Element, key: str, anchor: np.ndarray, direction: np.ndarray, view_id: int,
         *, priority: int, reason: str) -> None:
    cam = chain.cameras[view_id]
    z = float((cam.world_to_camera_array @ np.append(anchor, 1.0))[2])
    depth = z if z > 0 else float(np.linalg.norm(anchor - cam.position))
    distance = chain.s.pan_fraction * cam.width * depth / cam.K_array[0, 0]
    target = anchor + direction * distance / 2
    chain.add_operation(Operation(id=f"pan:{key}", kind="pan", target_key=key, instance_id=e.id,
                                  target=tuple(v4(target)), radius_m=max(chain.s.focus_min_radius_m, distance / 2),
                                  direction=tuple(v4(direction)), distance_m=r4(distance), view_id=view_id,
                                  priority=priority, reason=reason))


def _truncation(chain: Chain, e: Element) -> None:
    subject = f"{e.label} {e.id}"
    touching = [v for v in e.inst.views if v.touches_border]
    if not touching or e.primitive is None:
        return
    if any(o.instance_id == e.id and o.kind == "pan" for o in chain.operations):
        chain.step("truncation", subject, "positive", "mask touches the frame edge; already followed by a pan",
                   views=[v.view_id for v in touching])
        return
    view = touching[0]
    cam = chain.cameras[view.view_id]
    sides = border_sides(view, cam, chain.s.border_px)
    want = np.sum([SIDE_VECTORS[x] for x in sides], axis=0) if sides else np.zeros(2)
    prim = e.primitive
    if isinstance(prim, Cylinder):
        dirs = [prim.axis]
    elif isinstance(prim, Plane):
        dirs = list(prim.axes)
    else:
        dirs = list(prim.axes)
    c = e.centroid
    u0, v0, z0 = project(cam, c)
    best: tuple[float, np.ndarray] | None = None
    if np.linalg.norm(want) > 0 and z0 > 0:
        for d in dirs:
            for sgn in (1.0, -1.0):
                u1, v1, z1 = project(cam, c + sgn * d * 0.1 * max(prim.size, 0.1))
                if z1 <= 0:
                    continue
                delta = np.array([u1 - u0, v1 - v0])
                n = np.linalg.norm(delta)
                if n < 1e-9:
                    continue
                score = float(delta @ want / (n * np.linalg.norm(want)))
                if best is None or score > best[0]:
                    best = (score, sgn * d)
    if best is not None and best[0] > 0.3:
        direction, how = best[1], "the object's own 3D direction"
    else:
        R = cam.world_from_camera[:3, :3]
        w = want if np.linalg.norm(want) > 0 else np.array([1.0, 0.0])
        direction = R @ np.array([w[0], w[1], 0.0])
        direction = direction / np.linalg.norm(direction)
        how = "the image direction of the touched edge (no object axis points there)"
    chain.step("truncation", subject, "positive",
               f"mask touches the {', '.join(sides) or 'frame'} edge of view {view.view_id}: incomplete observation ⇒ "
               f"pan along {how} {fmt(direction)}", view=view.view_id, sides=sides, bbox=list(view.bbox))
    if isinstance(prim, Cylinder):
        anchor = prim.end if float(prim.axis @ direction) >= 0 else prim.start
    else:
        anchor = c + direction * prim.size / 2
    _pan(chain, e, f"instance:{e.id}", anchor, direction, view.view_id, priority=1,
         reason=f"{subject} is truncated by the {', '.join(sides) or 'frame'} edge of view {view.view_id}; "
         "pan to see the rest")
