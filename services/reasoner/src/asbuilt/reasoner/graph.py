"""Topological scene graph: fitted elements and their relations, each edge with its geometric evidence."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from asbuilt.core.errors import InputError
from asbuilt.core.messages.graph import GraphEdge, GraphNode
from asbuilt.core.messages.reasoner import CheckStep, InstanceInput, SiteContext

from .primitives import Box, Cylinder, Plane, Primitive, fit_box, fit_cylinder, fit_plane
from .settings import ReasonerSettings

PROXIMITY_POINTS = 1500


def r4(x: float) -> float:
    """A float rounded to 0.1 mm / 0.0001 for evidence dictionaries."""
    return round(float(x), 4)


def v4(v: np.ndarray) -> list[float]:
    """A vector as a list of rounded floats."""
    return [r4(x) for x in np.asarray(v).reshape(-1)]


def fmt(p: np.ndarray) -> str:
    """A point as '(x, y, z)' in metres with centimetre precision."""
    return "(" + ", ".join(f"{float(x):.2f}" for x in p) + ")"


def matches(label: str, words: list[str]) -> bool:
    """Whether `label` is one of `words` or ends with one ("water pipe" matches "pipe")."""
    lab = label.strip().lower()
    return any(lab == w or lab.endswith(" " + w) or lab.endswith("_" + w) for w in words)


def line_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (degrees, 0..90) between two undirected lines."""
    return float(np.degrees(np.arccos(np.clip(abs(float(a @ b)), 0.0, 1.0))))


def role_of(label: str, s: ReasonerSettings) -> str:
    """Role of a label: pipe, surface, opening, terminal, device (other plane labels) or other."""
    if matches(label, s.pipe_labels):
        return "pipe"
    if matches(label, s.surface_labels):
        return "surface"
    if matches(label, s.opening_labels):
        return "opening"
    if matches(label, s.terminal_labels):
        return "terminal"
    if matches(label, s.plane_labels):
        return "device"
    return "other"


@dataclass
class Element:
    """One instance prepared for reasoning: role, primitive (None without points), proximity sample (K, 3), AABB."""

    inst: InstanceInput
    role: str
    primitive: Primitive | None
    sample: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    _tree: cKDTree | None = field(default=None, repr=False)

    @property
    def id(self) -> int:
        return self.inst.id

    @property
    def label(self) -> str:
        return self.inst.label

    @property
    def centroid(self) -> np.ndarray:
        """Primitive centre when fitted, else the AABB centre (3,)."""
        prim = self.primitive
        return prim.center if prim is not None else (self.lo + self.hi) / 2

    def tree(self) -> cKDTree:
        """KD-tree over the proximity sample."""
        if self._tree is None:
            self._tree = cKDTree(self.sample)
        return self._tree

    def point_distance(self, p: np.ndarray) -> float:
        """Distance (m) from p (3,) to the nearest sampled point."""
        return float(self.tree().query(p)[0]) if len(self.sample) else float("inf")

    def aabb_gap(self, other: "Element") -> float:
        """Gap (m) between the two AABBs (0 when they overlap)."""
        d = np.maximum(0.0, np.maximum(self.lo - other.hi, other.lo - self.hi))
        return float(np.linalg.norm(d))


def build_elements(instances: list[InstanceInput], s: ReasonerSettings, steps: list[CheckStep]) -> list[Element]:
    """Fit each instance's primitive by role (pipes: cylinder, plane labels: plane, others: box), recording a step
    per fit; a failed fit falls back to a box and says why."""
    out: list[Element] = []
    rng = np.random.default_rng(s.seed)
    for inst in instances:
        pts = np.asarray(inst.points, dtype=np.float64)
        role = role_of(inst.label, s)
        subject = f"{inst.label} {inst.id}"
        if len(pts) == 0:
            steps.append(CheckStep(check="primitive_fit", subject=subject, inputs={"points": 0}, result="skipped",
                                   reason="no scan points assigned; geometry checks skip this instance"))
            z = np.zeros(3)
            out.append(Element(inst, role, None, np.zeros((0, 3)), z, z))
            continue
        prim: Primitive
        note = ""
        try:
            if role == "pipe":
                if len(pts) < s.min_cylinder_points:
                    raise InputError(f"needs at least {s.min_cylinder_points} points for a cylinder, got {len(pts)}")
                prim = fit_cylinder(pts, inlier_m=s.cylinder_inlier_m, max_points=s.fit_max_points, seed=s.seed)
            elif role in ("surface", "opening") or matches(inst.label, s.plane_labels):
                if len(pts) < s.min_plane_points:
                    raise InputError(f"needs at least {s.min_plane_points} points for a plane, got {len(pts)}")
                prim = fit_plane(pts, inlier_m=s.plane_inlier_m, iterations=s.ransac_iterations,
                                 max_points=s.fit_max_points, seed=s.seed)
            else:
                prim = fit_box(pts)
        except InputError as exc:
            prim = fit_box(pts)
            note = f"{exc.message}; fell back to an oriented box"
        except (ValueError, np.linalg.LinAlgError) as exc:
            prim = fit_box(pts)
            note = f"{role} fit failed on these points ({exc}); fell back to an oriented box"
        d = prim.to_dict()
        summary = {k: (v4(d[k]) if isinstance(d[k], list) else r4(d[k]) if isinstance(d[k], float) else d[k])
                   for k in ("kind", "radius", "length", "rmse", "normal", "half_extents", "coverage") if k in d}
        steps.append(CheckStep(check="primitive_fit", subject=subject, inputs={"points": int(len(pts)), "role": role},
                               result="info", reason=(note or f"fitted a {prim.kind}") + f": {summary}"))
        sample = pts if len(pts) <= PROXIMITY_POINTS else pts[rng.choice(len(pts), PROXIMITY_POINTS, replace=False)]
        out.append(Element(inst, role, prim, sample, pts.min(axis=0), pts.max(axis=0)))
    return out


def node_of(e: Element) -> GraphNode:
    """The graph node of an element: primitive dict plus role, scores, point count, AABB and views."""
    return GraphNode(
        id=e.id,
        label=e.label,
        primitive=e.primitive.to_dict() if e.primitive is not None else {"kind": "none"},
        attributes={
            "role": e.role,
            "label_probability": float(e.inst.label_probability),
            "mask_score": float(e.inst.mask_score),
            "points": int(len(e.inst.points)),
            "aabb": [v4(e.lo), v4(e.hi)],
            "views": [v.view_id for v in e.inst.views],
        },
    )


@dataclass(frozen=True)
class SitePlane:
    """A surface known from the site context (floor or ceiling height), unbounded in x and y."""

    name: str
    plane: Plane


def site_planes(site: SiteContext) -> list[SitePlane]:
    """Floor and ceiling of the site as unbounded horizontal planes (normal +z)."""
    out = []
    for name, z in (("site_floor", site.floor_z), ("site_ceiling", site.ceiling_z)):
        if z is not None:
            out.append(SitePlane(name, Plane(np.array([0.0, 0.0, 1.0]), float(z), np.array([0.0, 0.0, float(z)]),
                                             np.eye(3)[:2], np.array([np.inf, np.inf]), 0.0, 1.0, 1.0, 0)))
    return out


def end_edges(edges: list[GraphEdge], pipe: int, end: int, relations: tuple[str, ...]) -> list[GraphEdge]:
    """Edges of `relations` that use end `end` of pipe `pipe`."""
    out = []
    for e in edges:
        if e.relation not in relations:
            continue
        if e.source == pipe and e.evidence.get("source_end") == end:
            out.append(e)
        elif e.target == pipe and e.evidence.get("target_end") == end:
            out.append(e)
    return out


def closest_between_lines(
    p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray, *, parallel_eps: float = 1e-6
) -> tuple[float, float] | None:
    """Parameters (s, t) of the closest points p1 + s d1 and p2 + t d2 of two infinite lines (unit d1, d2);
    None if parallel (1 - (d1·d2)² below parallel_eps)."""
    b = float(d1 @ d2)
    den = 1.0 - b * b
    if den < parallel_eps:
        return None
    w = p1 - p2
    d, e = float(d1 @ w), float(d2 @ w)
    return (b * e - d) / den, (e - b * d) / den


def connect_tolerance(ra: float, rb: float, s: ReasonerSettings) -> float:
    """End-to-end joint tolerance (m) for two pipes of radii ra, rb."""
    return s.connect_abs_m + s.connect_rel * (ra + rb)


def _pipe_pipe(a: Element, b: Element, s: ReasonerSettings) -> list[GraphEdge]:
    ca, cb = a.primitive, b.primitive
    assert isinstance(ca, Cylinder) and isinstance(cb, Cylinder)
    edges: list[GraphEdge] = []
    tol = connect_tolerance(ca.radius, cb.radius, s)
    angle = line_angle_deg(ca.axis, cb.axis)
    used_a: set[int] = set()
    used_b: set[int] = set()
    for ea in (0, 1):
        for eb in (0, 1):
            pa, pb = ca.endpoint(ea), cb.endpoint(eb)
            dist = float(np.linalg.norm(pa - pb))
            joint, kind = (pa + pb) / 2, "end_to_end"
            if dist > tol and angle > 20.0:
                st = closest_between_lines(pa, ca.outward(ea), pb, cb.outward(eb))
                reach = tol + 2 * (ca.radius + cb.radius)
                if st is not None and -tol <= st[0] <= reach and -tol <= st[1] <= reach:
                    qa, qb = pa + st[0] * ca.outward(ea), pb + st[1] * cb.outward(eb)
                    if np.linalg.norm(qa - qb) <= tol:
                        dist, joint, kind = float(np.linalg.norm(qa - qb)), (qa + qb) / 2, "elbow"
            if dist <= tol and ea not in used_a and eb not in used_b:
                used_a.add(ea)
                used_b.add(eb)
                edges.append(GraphEdge(source=a.id, target=b.id, relation="connects", evidence={
                    "kind": kind, "source_end": ea, "target_end": eb, "distance_m": r4(dist), "tolerance_m": r4(tol),
                    "angle_deg": r4(angle), "joint": v4(joint)}))
    for src, dst, used in ((a, b, used_a), (b, a, used_b)):
        cs, cd = src.primitive, dst.primitive
        assert isinstance(cs, Cylinder) and isinstance(cd, Cylinder)
        if angle < 20.0:
            continue
        for e in (0, 1):
            if e in used:
                continue
            p = cs.endpoint(e)
            q, t = cd.closest_on_axis(p)
            d = float(np.linalg.norm(p - q))
            tol_t = cd.radius + s.connect_abs_m + s.connect_rel * cs.radius
            margin = cd.radius / max(cd.length, 1e-9)
            if d <= tol_t and margin < t < 1 - margin:
                used.add(e)
                edges.append(GraphEdge(source=src.id, target=dst.id, relation="connects", evidence={
                    "kind": "tee", "source_end": e, "target_end": None, "distance_to_axis_m": r4(d),
                    "tolerance_m": r4(tol_t), "angle_deg": r4(angle), "joint": v4(q), "axis_parameter": r4(t)}))
    return edges


def terminates(c: Cylinder, end: int, plane: Plane, s: ReasonerSettings, *, tol: float) -> dict[str, Any] | None:
    """Evidence that end `end` of pipe `c` ends in `plane` within `tol` (m) and inside its extent, the axis not
    parallel to it and the pipe's body on one side; None when it does not."""
    p = c.endpoint(end)
    dist = abs(float(plane.signed_distance(p)))
    incidence = 90.0 - line_angle_deg(c.axis, plane.normal)
    other = abs(float(plane.signed_distance(c.endpoint(1 - end))))
    inside = plane.inside(p, s.extent_margin_m + c.radius)
    if dist <= tol and inside and incidence >= s.terminate_min_angle_deg and other > dist:
        return {"source_end": end, "distance_m": r4(dist), "tolerance_m": r4(tol), "incidence_deg": r4(incidence),
                "point": v4(p)}
    return None


def _attach_pipe(c: Cylinder, plane: Plane, s: ReasonerSettings) -> dict[str, Any] | None:
    angle = line_angle_deg(c.axis, plane.normal)
    parallel_dev = 90.0 - angle
    if parallel_dev > s.attach_max_angle_deg:
        return None
    dists = np.abs(plane.signed_distance(np.stack([c.start, c.end])))
    gap = float(dists.mean()) - c.radius
    if not (-c.radius <= gap <= s.attach_max_gap_m):
        return None
    ts = np.linspace(0.0, 1.0, 11)
    along = c.start + np.outer(ts, c.end - c.start)
    overlap = float(np.mean([plane.inside(q, s.extent_margin_m) for q in along]))
    if overlap < 0.5:
        return None
    return {"gap_m": r4(gap), "parallel_deviation_deg": r4(parallel_dev), "overlap": r4(overlap)}


def _attach_device(e: Element, plane: Plane, s: ReasonerSettings) -> dict[str, Any] | None:
    sd = plane.signed_distance(e.sample)
    gap = float(np.abs(sd).min())
    if np.sign(sd.min()) != np.sign(sd.max()):
        gap = 0.0
    if gap > s.attach_max_gap_m or not plane.inside(e.centroid, s.extent_margin_m):
        return None
    ev: dict[str, Any] = {"gap_m": r4(gap), "centroid": v4(e.centroid)}
    if isinstance(e.primitive, Plane):
        ev["parallel_deviation_deg"] = r4(line_angle_deg(e.primitive.normal, plane.normal))
        if ev["parallel_deviation_deg"] > s.attach_max_angle_deg:
            return None
    return ev


def build_edges(elements: list[Element], site: SiteContext, s: ReasonerSettings) -> list[GraphEdge]:
    """All geometric relations between fitted elements; the site floor/ceiling appear as target -1.

    connects: pipe ends within `connect_tolerance` of each other (or of the corner their axes meet at: elbow),
    or a pipe end within the other pipe's radius plus tolerance of its axis (tee); terminates_at: an end within
    `terminate_abs_m` + radius of a surface, inside its extent, the axis at least `terminate_min_angle_deg` off
    the surface; ends_with: an end within `ends_with_abs_m` + radius of a terminal device; attached_to: a pipe
    parallel to a surface (within `attach_max_angle_deg`) at a gap up to `attach_max_gap_m` over at least half
    its length, or a device within that gap of its nearest surface; adjacent: any other pair whose points come
    within `adjacent_gap_m` (kind "in" for a door or window in a wall)."""
    fitted = [e for e in elements if e.primitive is not None]
    pipes = [e for e in fitted if e.role == "pipe" and isinstance(e.primitive, Cylinder)]
    surfaces = [e for e in fitted if e.role == "surface" and isinstance(e.primitive, Plane)]
    terminals = [e for e in fitted if e.role == "terminal"]
    devices = [e for e in fitted if e.role in ("terminal", "device", "other")]
    edges: list[GraphEdge] = []
    radius = {p.id: p.primitive.radius for p in pipes if isinstance(p.primitive, Cylinder)}
    for i, a in enumerate(pipes):
        for b in pipes[i + 1:]:
            ra, rb = radius[a.id], radius[b.id]
            if a.aabb_gap(b) <= connect_tolerance(ra, rb, s) + 2 * (ra + rb):
                edges.extend(_pipe_pipe(a, b, s))
    planes = site_planes(site)
    for p in pipes:
        c = p.primitive
        assert isinstance(c, Cylinder)
        for end in (0, 1):
            tol = s.terminate_abs_m + c.radius
            hit = False
            for w in surfaces:
                ev = terminates(c, end, w.primitive, s, tol=tol)  # type: ignore[arg-type]
                if ev is not None:
                    hit = True
                    edges.append(GraphEdge(source=p.id, target=w.id, relation="terminates_at",
                                           evidence={**ev, "surface": w.label}))
            if not hit:
                for sp in planes:
                    ev = terminates(c, end, sp.plane, s, tol=tol)
                    if ev is not None:
                        edges.append(GraphEdge(source=p.id, target=-1, relation="terminates_at",
                                               evidence={**ev, "surface": sp.name}))
            point = c.endpoint(end)
            for t in terminals:
                tol_t = s.ends_with_abs_m + c.radius
                d = t.point_distance(point)
                if isinstance(t.primitive, Box):
                    d = min(d, t.primitive.distance(point))
                if d <= tol_t:
                    edges.append(GraphEdge(source=p.id, target=t.id, relation="ends_with", evidence={
                        "source_end": end, "distance_m": r4(d), "tolerance_m": r4(tol_t), "device": t.label,
                        "point": v4(point)}))
        for w in surfaces:
            ev = _attach_pipe(c, w.primitive, s)  # type: ignore[arg-type]
            if ev is not None:
                edges.append(GraphEdge(source=p.id, target=w.id, relation="attached_to",
                                       evidence={**ev, "surface": w.label}))
    for d in devices:
        best: tuple[float, Element, dict[str, Any]] | None = None
        for w in surfaces:
            ev = _attach_device(d, w.primitive, s)  # type: ignore[arg-type]
            if ev is not None and (best is None or ev["gap_m"] < best[0]):
                best = (ev["gap_m"], w, ev)
        if best is not None:
            edges.append(GraphEdge(source=d.id, target=best[1].id, relation="attached_to",
                                   evidence={**best[2], "surface": best[1].label}))
    edges.extend(_adjacent(fitted, edges, s))
    return edges


def _adjacent(fitted: list[Element], edges: list[GraphEdge], s: ReasonerSettings) -> list[GraphEdge]:
    linked = {frozenset((e.source, e.target)) for e in edges}
    out: list[GraphEdge] = []
    for i, a in enumerate(fitted):
        for b in fitted[i + 1:]:
            if frozenset((a.id, b.id)) in linked or a.aabb_gap(b) > s.adjacent_gap_m:
                continue
            dist, idx = b.tree().query(a.sample, k=1)
            k = int(np.argmin(dist))
            dmin = float(dist[k])
            if dmin > s.adjacent_gap_m:
                continue
            ev: dict[str, Any] = {"distance_m": r4(dmin), "contact": v4((a.sample[k] + b.sample[idx[k]]) / 2),
                                  "kind": "near"}
            pa, pb = a.primitive, b.primitive
            if isinstance(pa, Plane) and isinstance(pb, Plane):
                ev["angle_deg"] = r4(line_angle_deg(pa.normal, pb.normal))
            for host, guest in ((a, b), (b, a)):
                hp = host.primitive
                if host.role == "surface" and guest.role == "opening" and isinstance(hp, Plane):
                    depth = abs(float(hp.signed_distance(guest.centroid)))
                    if hp.inside(guest.centroid, s.extent_margin_m) and depth <= s.adjacent_gap_m + 0.15:
                        ev.update(kind="in", host=host.id, depth_m=r4(depth))
            out.append(GraphEdge(source=a.id, target=b.id, relation="adjacent", evidence=ev))
    return out
