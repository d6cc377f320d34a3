"""Lift 2D masks onto the scan: frame transforms, pixel back-projection, visible scan-point assignment, merging."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Similarity:
    """x_cloud = scale · R · x_splat + t (splat/render frame → cloud frame)."""

    scale: float
    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)

    @classmethod
    def identity(cls) -> "Similarity":
        return cls(1.0, np.eye(3), np.zeros(3))

    @classmethod
    def from_dict(cls, d: dict) -> "Similarity":
        return cls(float(d["scale"]), np.asarray(d["rotation"], float).reshape(3, 3), np.asarray(d["translation"], float).reshape(3))

    def to_cloud(self, xyz_splat: np.ndarray) -> np.ndarray:
        """(N, 3) splat-frame points → (N, 3) cloud-frame points."""
        return self.scale * np.asarray(xyz_splat, float) @ self.rotation.T + self.translation

    def to_splat(self, xyz_cloud: np.ndarray) -> np.ndarray:
        """(N, 3) cloud-frame points → (N, 3) splat-frame points."""
        return (np.asarray(xyz_cloud, float) - self.translation) @ self.rotation / self.scale

    def camera_to_cloud(self, world_to_camera_splat: np.ndarray) -> np.ndarray:
        """A splat-frame world_to_camera (4, 4) → the same physical camera as a cloud-frame world_to_camera (4, 4).

        K is unchanged: a uniform scale of the world does not change the image."""
        T = np.asarray(world_to_camera_splat, float)
        R_cw = T[:3, :3]
        centre_splat = -R_cw.T @ T[:3, 3]
        centre_cloud = self.to_cloud(centre_splat[None])[0]
        R_new = R_cw @ self.rotation.T
        out = np.eye(4)
        out[:3, :3] = R_new
        out[:3, 3] = -R_new @ centre_cloud
        return out


def backproject_pixels(K: np.ndarray, world_to_camera: np.ndarray, depth_m: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """World points (M, 3) of the pixels where `mask` (H, W) bool holds and depth (H, W) is finite and > 0.

    Pixel centres are at integer coordinates + 0.5; depth is along the optical axis (OpenCV axes)."""
    K = np.asarray(K, float)
    T = np.asarray(world_to_camera, float)
    valid = mask & np.isfinite(depth_m) & (depth_m > 0)
    v, u = np.nonzero(valid)
    z = depth_m[v, u].astype(float)
    x = (u + 0.5 - K[0, 2]) / K[0, 0] * z
    y = (v + 0.5 - K[1, 2]) / K[1, 1] * z
    cam = np.stack([x, y, z], axis=1)
    R, t = T[:3, :3], T[:3, 3]
    return (cam - t) @ R


def project_points(K: np.ndarray, world_to_camera: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) world points: returns pixel coordinates (N, 2) float (u, v) and camera depth z (N,)."""
    K = np.asarray(K, float)
    T = np.asarray(world_to_camera, float)
    cam = np.asarray(xyz, float) @ T[:3, :3].T + T[:3, 3]
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * cam[:, 0] / z + K[0, 2]
        v = K[1, 1] * cam[:, 1] / z + K[1, 2]
    return np.stack([u, v], axis=1), z


def visible_pixels(
    K: np.ndarray,
    world_to_camera: np.ndarray,
    depth_m: np.ndarray,
    xyz: np.ndarray,
    *,
    abs_tol: float,
    rel_tol: float = 0.02,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which points (N, 3) (same frame and units as the camera) are visible in the rendered depth (H, W).

    A point is visible when it projects inside the image in front of the camera and its depth is within
    abs_tol + rel_tol · depth + the pixel's depth slope (`depth_slope`) of the rendered depth at its pixel. Returns (indices (V,), rows (V,), cols (V,))."""
    h, w = depth_m.shape
    uv, z = project_points(K, world_to_camera, xyz)
    ok = np.isfinite(z) & (z > 1e-6)
    u = np.floor(uv[:, 0]).astype(np.int64, copy=False)
    v = np.floor(uv[:, 1]).astype(np.int64, copy=False)
    ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
    idx = np.nonzero(ok)[0]
    u, v, z = u[idx], v[idx], z[idx]
    d = depth_m[v, u]
    slope = depth_slope(depth_m)[v, u]
    good = np.isfinite(d) & (d > 0) & (np.abs(z - d) <= abs_tol + rel_tol * d + slope)
    return idx[good], v[good], u[good]


def depth_slope(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) depth change per pixel of the surface each pixel sees: per axis the smaller of the forward and
    backward differences (so a depth edge, steep on one side only, adds nothing), the larger of the two axes.
    A surface seen at a grazing angle changes depth fast within one pixel; its points need that much slack."""
    d = np.where(np.isfinite(depth_m), depth_m, np.nan).astype(np.float64)
    out = np.zeros_like(d)
    for axis in (0, 1):
        diff = np.abs(np.diff(d, axis=axis))
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 0)
        back = np.pad(diff, pad, constant_values=np.nan)
        pad[axis] = (0, 1)
        fwd = np.pad(diff, pad, constant_values=np.nan)
        one = np.fmin(back, fwd)
        out = np.fmax(out, np.nan_to_num(one, nan=0.0))
    return out


def assign_mask_points(masks: np.ndarray, visible: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[np.ndarray]:
    """Scan-point indices per mask: the visible points (`visible_pixels`: indices, rows, cols) whose pixel lies in
    the mask. masks (M, H, W) bool. Returns M sorted int64 index arrays.
    A point can fall in several masks when masks overlap; merging decides its one owner."""
    idx, rows, cols = visible
    return [np.sort(idx[m[rows, cols]]).astype(np.int64) for m in masks]


def touches_border(mask: np.ndarray, margin: int = 1) -> bool:
    """True when a (H, W) mask reaches within `margin` pixels of the image frame (a truncated observation)."""
    if not mask.any():
        return False
    return bool(mask[:margin].any() or mask[-margin:].any() or mask[:, :margin].any() or mask[:, -margin:].any())


def principal_direction(points: np.ndarray) -> np.ndarray:
    """Unit direction (3,) of largest spread of (N, 3) points (PCA); +x for fewer than 2 points."""
    if len(points) < 2:
        return np.array([1.0, 0.0, 0.0])
    c = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    return vt[0] / np.linalg.norm(vt[0])


@dataclass
class Evidence:
    """One observation of an instance: the view, the mask, its score and the label the VLM gave it."""

    view: int
    mask: int
    score: float
    label: str
    probability: float
    n_points: int
    truncated: bool = False

    def key(self) -> tuple:
        """What makes two observations one: every field (a copy carried over by a cut or a join is the same one)."""
        return (self.view, self.mask, self.score, self.label, self.probability, self.n_points, self.truncated)

    def to_dict(self) -> dict:
        return {
            "view": self.view,
            "mask": self.mask,
            "score": self.score,
            "label": self.label,
            "probability": self.probability,
            "n_points": self.n_points,
            "truncated": self.truncated,
        }


def unique_evidence(evidence) -> list[Evidence]:
    """The observations of `evidence` (Evidence iterable) in order, each once (`Evidence.key`)."""
    out, held = [], set()
    for e in evidence:
        if e.key() not in held:
            held.add(e.key())
            out.append(e)
    return out


@dataclass
class Instance:
    """A 3D instance on the scan: its evidence; its points are where `InstanceMap.owner == id`."""

    id: int
    evidence: list[Evidence] = field(default_factory=list)

    CONFIDENT_SCORE = 0.7
    CONFIDENT_PROBABILITY = 0.9

    def __post_init__(self) -> None:
        self.evidence = unique_evidence(self.evidence)

    def add_evidence(self, evidence) -> None:
        """Take the observations among `evidence` (Evidence iterable) that this instance does not hold yet: pieces of
        one instance cut apart and joined again carry copies of the same observations, which count once."""
        self.evidence[:] = unique_evidence([*self.evidence, *evidence])

    def label_votes(self) -> dict[str, float]:
        """Summed score·probability per label over the evidence ('unknown' excluded); truncated observations
        (mask touching the frame) count half, as they saw only part of the object. When some observations are
        confident (mask score ≥ 0.7 and probability ≥ 0.9) only those vote: unsure looks (a close-up of a
        fragment, a grazing view) cannot flip a label a clear view gave."""
        votes: dict[str, float] = {}
        sure = [e for e in self.evidence if e.label != "unknown" and e.score >= self.CONFIDENT_SCORE
                and e.probability >= self.CONFIDENT_PROBABILITY]
        for e in sure or self.evidence:
            if e.label != "unknown":
                w = 0.5 if e.truncated else 1.0
                votes[e.label] = votes.get(e.label, 0.0) + w * e.score * e.probability
        return votes

    @property
    def label(self) -> str:
        votes = self.label_votes()
        return max(votes, key=lambda k: (votes[k], k)) if votes else "unknown"

    @property
    def probability(self) -> float:
        """Highest label probability any observation gave the winning label."""
        lab = self.label
        return max((e.probability for e in self.evidence if e.label == lab), default=0.0)

    @property
    def best_score(self) -> float:
        """Highest mask score among the observations that carry the winning label."""
        lab = self.label
        return max((e.score for e in self.evidence if e.label == lab), default=0.0)

    @property
    def views(self) -> list[int]:
        return sorted({e.view for e in self.evidence})

    def confident(self, score_min: float, prob_min: float) -> bool:
        """True when one observation of the winning label has mask score ≥ score_min and probability ≥ prob_min."""
        lab = self.label
        return any(e.label == lab and e.score >= score_min and e.probability >= prob_min for e in self.evidence)

    def to_dict(self) -> dict:
        return {"id": self.id, "evidence": [e.to_dict() for e in self.evidence]}

    @classmethod
    def from_dict(cls, d: dict) -> "Instance":
        return cls(int(d["id"]), [Evidence(**e) for e in d["evidence"]])


class InstanceMap:
    """All instances of a job over an N-point scan; every scan point has at most one owner (-1 = none).

    `owner` (N,) int32 and `strength` (N,) float32: the score·probability of the observation that won the point."""

    def __init__(self, n_points: int) -> None:
        self.owner = np.full(n_points, -1, np.int32)
        self.strength = np.zeros(n_points, np.float32)
        self.instances: dict[int, Instance] = {}
        self.next_id = 0

    def split_off(self, source: int, points: np.ndarray) -> int:
        """A new instance holding scan points `points` (K,) with a copy of instance source's evidence (a piece cut
        off it); returns its id."""
        new = self.next_id
        self.next_id += 1
        self.instances[new] = Instance(new, [Evidence(**e.to_dict()) for e in self.instances[source].evidence])
        self.owner[points] = new
        return new

    def points_of(self, inst_id: int) -> np.ndarray:
        """Scan-point indices (K,) int64 owned by `inst_id`."""
        return np.nonzero(self.owner == inst_id)[0]

    def overlapping(self, points: np.ndarray, *, iou_merge: float = 0.3, containment_merge: float = 0.6) -> int | None:
        """The existing instance a mask's points (K,) most likely continue, whatever its label: the best IoU
        ≥ iou_merge, or the points lying ≥ containment_merge inside it; None when there is none."""
        points = np.unique(np.asarray(points, np.int64))
        if not len(points):
            return None
        owners = self.owner[points]
        owned = owners[owners >= 0]
        best, best_key = None, None
        for i, c in zip(*np.unique(owned, return_counts=True)):
            size = int((self.owner == i).sum())
            iou = c / (len(points) + size - c)
            if iou >= iou_merge or c / len(points) >= containment_merge:
                if best_key is None or (iou, c) > best_key:
                    best, best_key = int(i), (iou, c)
        return best

    def add_observation(
        self,
        points: np.ndarray,
        evidence: Evidence,
        *,
        iou_merge: float = 0.3,
        containment_merge: float = 0.6,
    ) -> tuple[int, str]:
        """Merge one mask's scan points (K,) with its evidence into the map; returns (instance id, decision).

        The observation joins the existing instance it overlaps most when the overlap is strong:
        IoU ≥ iou_merge, or (same label and the new points lie ≥ containment_merge inside it, or it
        lies that much inside the new points). Otherwise it starts a new instance. Contested points go
        to the stronger observation, except between sizes three times apart, where the smaller (a part seen
        in detail, a door in a wall) keeps them; no point ends in two instances."""
        points = np.unique(np.asarray(points, np.int64))
        strength = float(evidence.score * evidence.probability)
        target, decision = None, "new"
        if len(points):
            owners = self.owner[points]
            owned = owners[owners >= 0]
            if len(owned):
                ids, counts = np.unique(owned, return_counts=True)
                sizes = {int(i): int((self.owner == i).sum()) for i in ids}
                best = None
                for i, c in zip(ids.tolist(), counts.tolist()):
                    inst = self.instances[i]
                    union = len(points) + sizes[i] - c
                    iou = c / union if union else 0.0
                    inside_new = c / len(points)
                    inside_old = c / sizes[i] if sizes[i] else 0.0
                    same = inst.label == evidence.label
                    if iou >= iou_merge or (same and max(inside_new, inside_old) >= containment_merge):
                        key = (iou, c)
                        if best is None or key > best[0]:
                            best = (key, i, same)
                if best is not None:
                    target = best[1]
                    decision = "merged" if best[2] else "merged_conflicting_label"
        if target is None:
            target = self.next_id
            self.next_id += 1
            self.instances[target] = Instance(target)
        self.instances[target].add_evidence([evidence])
        cur = self.owner[points]
        take = (cur == target) | (cur < 0) | (self.strength[points] < strength)
        for other in np.unique(cur[(cur >= 0) & (cur != target)]).tolist():
            size = int((self.owner == other).sum())
            if len(points) * 3 <= size:
                # A much smaller observation inside another instance is a distinct part seen in detail: it wins.
                take |= cur == other
            elif len(points) >= 3 * size:
                # A much larger one (a wall mask over a door) does not swallow the part.
                take &= cur != other
        chosen = points[take]
        self.owner[chosen] = target
        self.strength[chosen] = np.maximum(self.strength[chosen], strength)
        return target, decision

    def prune(self, min_points: int, *, small_ok=None, min_small: int = 1) -> list[int]:
        """Drop instances owning fewer than `min_points` points (their points become unowned), except those of at
        least `min_small` points for which `small_ok(instance)` holds; returns dropped ids."""
        counts = np.bincount(self.owner[self.owner >= 0], minlength=self.next_id) if self.next_id else np.zeros(0, int)
        dropped = [i for i, inst in list(self.instances.items()) if counts[i] < min_points
                   and not (small_ok is not None and counts[i] >= min_small and small_ok(inst))]
        for i in dropped:
            del self.instances[i]
            sel = self.owner == i
            self.owner[sel] = -1
            self.strength[sel] = 0.0
        return dropped

    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """(JSON part, arrays part) for checkpointing."""
        return (
            {"next_id": self.next_id, "instances": [inst.to_dict() for inst in self.instances.values()]},
            {"owner": self.owner, "strength": self.strength},
        )

    @classmethod
    def from_state(cls, meta: dict, arrays: dict[str, np.ndarray]) -> "InstanceMap":
        m = cls(len(arrays["owner"]))
        m.owner = np.asarray(arrays["owner"], np.int32).copy()
        m.strength = np.asarray(arrays["strength"], np.float32).copy()
        m.next_id = int(meta["next_id"])
        m.instances = {int(d["id"]): Instance.from_dict(d) for d in meta["instances"]}
        return m


PLANAR_LABELS = ("door", "window", "partition", "wall", "floor", "ceiling")
"""Labels whose fragments from different views join when coplanar and touching."""
LINEAR_LABELS = ("pipe",)
"""Labels whose fragments join when on one axis and touching."""


def fit_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), unit direction (3,)) of the line through (N, 3) points (PCA)."""
    return points.mean(axis=0), principal_direction(points)


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), unit normal (3,)) of the least-squares plane through (N, 3) points."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[2]


def _absorb(imap, a: int, b: int, points) -> None:
    """Move instance b's scan points (a mask or index array) and evidence into instance a, then drop b."""
    imap.owner[points] = a
    imap.instances[a].add_evidence(imap.instances[b].evidence)
    del imap.instances[b]


def _touching_part(imap: InstanceMap, xyz: np.ndarray, b: int, tree, gap_m: float,
                   link_m: float = 0.15) -> np.ndarray | None:
    """Scan point indices of the connected parts of instance b (points linked closer than link_m) that come within
    gap_m of the points in tree (a cKDTree over another instance's metre points); None when that is all of b."""
    from .recut import connected_parts

    idx = imap.points_of(b)
    if len(idx) < 2:
        return None
    comp = connected_parts(xyz[idx], link_m)
    near = np.isin(comp, comp[tree.query(xyz[idx], k=1, distance_upper_bound=gap_m)[0] <= gap_m])
    return None if near.all() else idx[near]


def _line_like(p: np.ndarray, width_share: float = 0.05) -> bool:
    """Whether (N, 3) metre points form a line rather than a plate (their second principal spread under
    width_share of the first): a plate's edge seen end-on, whose own plane is no plane."""
    if len(p) < 3:
        return True
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(sv[1] < width_share * sv[0])


def _in_plane_of(a: np.ndarray, b: np.ndarray, ca: np.ndarray, na: np.ndarray, small_share: float, in_plane_m: float,
                 angle_deg: float, edge_m: float = 0.03, touch_m: float = 0.05) -> bool:
    """Whether plate piece b (M, 3), whose fitted plane disagrees with a's (centre ca, unit normal na), still
    lies in a's plate: b under small_share of a's points or a line (`_line_like`), with 90% of its points within
    in_plane_m of a's plane (edge_m for a line: a plate's end face is as wide as the plate is thick); or a and b
    both lines, parallel within angle_deg and closer than touch_m (two columns of one plate seen edge-on)."""
    from scipy.spatial import cKDTree

    line_b = _line_like(b)
    if line_b and _line_like(a):
        da, db = fit_axis(a)[1], fit_axis(b)[1]
        return (abs(float(da @ db)) >= np.cos(np.deg2rad(angle_deg))
                and float(cKDTree(a).query(b, k=1)[0].min()) <= touch_m)
    if not (line_b or len(b) <= small_share * len(a)):
        return False
    return float(np.percentile(np.abs((b - ca) @ na), 90)) <= (edge_m if line_b else in_plane_m)


def merge_coplanar_fragments(imap: InstanceMap, xyz: np.ndarray, *, labels: tuple[str, ...] = PLANAR_LABELS + LINEAR_LABELS,
                             angle_deg: float = 10.0, offset_m: float = 0.08, gap_m: float = 0.25,
                             sample: int = 2000, apart=None, whole: tuple[str, ...] = ("partition",),
                             small_share: float = 0.25, in_plane_m: float = 0.02,
                             known_joints: list | None = None) -> list[tuple[int, int]]:
    """Join same-label instances that lie in one plane (planar labels) or on one axis (pipes) and touch: the
    parts of one door, wall or pipe run seen from different views. A planar piece whose own plane is unsure (under
    small_share of the other's points: a strip along the plate's edge seen at a grazing angle; or a line: the
    plate's edge seen end-on) is in the other's plane when 90% of its points lie within in_plane_m of it
    (`_in_plane_of`). xyz (N, 3) metres; apart(a, b) -> bool, when
    given, vetoes joining instances a and b (two plates with a seam between them). Returns (kept id, absorbed id)
    pairs; the larger instance survives. An instance of a label in whole (a single plate) takes only the
    connected parts of the other that touch it: a fragment strewn over a row of plates joins none of them whole.
    known_joints are (3,) metre points where pipe runs branch (`junction_points`): no run is joined across one."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    merged: list[tuple[int, int]] = []
    joints = (junction_points(imap, xyz, known=known_joints)
              if any(i.label in LINEAR_LABELS for i in imap.instances.values()) else [])
    changed = True
    while changed:
        changed = False
        by_label: dict[str, list[int]] = {}
        for inst in imap.instances.values():
            if inst.label in labels:
                by_label.setdefault(inst.label, []).append(inst.id)
        for ids in by_label.values():
            pts = {}
            for i in ids:
                idx = imap.points_of(i)
                if len(idx) >= 3:
                    p = xyz[idx]
                    pts[i] = p[rng.choice(len(p), sample, replace=False)] if len(p) > sample else p
            order = sorted(pts, key=lambda i: -len(imap.points_of(i)))
            linear = imap.instances[order[0]].label in LINEAR_LABELS if order else False
            for a_pos, a in enumerate(order):
                ca, na = fit_axis(pts[a]) if linear else fit_plane(pts[a])
                tree = None
                for b in order[a_pos + 1:]:
                    cb, nb = fit_axis(pts[b]) if linear else fit_plane(pts[b])
                    if abs(float(na @ nb)) < np.cos(np.deg2rad(angle_deg)) and (
                            linear or not _in_plane_of(pts[a], pts[b], ca, na, small_share, in_plane_m, angle_deg)):
                        continue
                    d = cb - ca
                    off = np.linalg.norm(d - (d @ na) * na) if linear else abs(float(d @ na))
                    if off > offset_m:
                        continue
                    tree = tree or cKDTree(pts[a])
                    if float(tree.query(pts[b], k=1)[0].min()) > gap_m:
                        continue
                    spans = facing_spans(pts[a], pts[b]) if linear else None
                    if linear and (joint_between(pts[a], pts[b], joints, {a, b}, spans=spans) or branch_in_gap(
                            pts[a], pts[b], [p for i, p in pts.items() if i not in (a, b)], spans=spans)):
                        continue
                    if apart is not None and apart(a, b):
                        continue
                    part = _touching_part(imap, xyz, b, tree, gap_m) if imap.instances[a].label in whole else None
                    if part is None:
                        _absorb(imap, a, b, imap.owner == b)
                    else:
                        imap.owner[part] = a
                    merged.append((a, b))
                    changed = True
                    break
                if changed:
                    break
            if changed:
                break
    return merged


JUNCTION_LABELS = ("pipe", "sprinkler", "valve")
"""Labels of the instances whose ends (pipes) or centres (devices) mark a joint on a pipe run."""


def pipe_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """(centre (3,), unit axis (3,), t_min, t_max, median radius) of a pipe's (N, 3) points, metres."""
    c, d = fit_axis(points)
    t = (points - c) @ d
    radial = np.linalg.norm((points - c) - t[:, None] * d, axis=1)
    return c, d, float(t.min()), float(t.max()), float(np.median(radial))


AIM_M = 0.06
"""A pipe ending beside another makes a joint on it only when its axis passes within the other's radius + this
of the other's axis, or the two are offset plumb (`aims_at`): a riser passing a hand's width beside a main (its
top hidden behind the main) makes none."""


DEVICE_REACH_M = 0.08
"""An inline device (a valve) sits on the run it cuts: its centre within the run's radius + this of the axis (the
body bulges to twice the pipe's radius, the stem and lever rise above it); a patch of ceiling named a valve 10-15
cm above a branch cuts nothing."""


def aims_at(q: np.ndarray, qd: np.ndarray, c: np.ndarray, d: np.ndarray, within_m: float,
            plumb_cos: float = 0.85) -> bool:
    """Whether a pipe on the line through q (3,) along unit qd (3,) can join the one on the line through c along
    unit d (metres, z up): its line passes within within_m of the other's (a branch or a drop points at the run
    it leaves), or the two lines are offset plumb (their common normal within acos(plumb_cos) of vertical: a
    riser or a drop too short to be seen joins two level runs). Parallel lines never do."""
    n = np.cross(qd, d)
    norm = float(np.linalg.norm(n))
    if norm <= 1e-9:
        return False
    return abs(float((q - c) @ n)) / norm <= within_m or abs(float(n[2])) / norm >= plumb_cos


def junction_points(imap: InstanceMap, xyz: np.ndarray, *, min_points: int = 10,
                    known: list | None = None) -> list[tuple[int, np.ndarray, np.ndarray | None]]:
    """Where pipe runs have joints: (instance id, point (3,), axis (3,) or None) for both axis ends of every pipe
    instance and the centre of every sprinkler / valve instance, plus the `known` (3,) points where a run was
    found to branch before (a tee on its axis, instance id -1). xyz (N, 3) metres."""
    out: list[tuple[int, np.ndarray, np.ndarray | None]] = [(-1, np.asarray(q, float), None) for q in known or []]
    for inst in imap.instances.values():
        if inst.label not in JUNCTION_LABELS:
            continue
        idx = imap.points_of(inst.id)
        if len(idx) < min_points:
            continue
        p = xyz[idx]
        if inst.label == "pipe":
            c, d, t0, t1, _ = pipe_axis(p)
            out.append((inst.id, c + t0 * d, d))
            out.append((inst.id, c + t1 * d, d))
        else:
            out.append((inst.id, p.mean(axis=0), None))
    return out


def _joint_hits(axis: tuple[np.ndarray, np.ndarray, float, float, float], joints, skip: set[int], *,
                reach_m: float, collinear_cos: float = 0.5, aim_m: float = AIM_M,
                device_reach_m: float = DEVICE_REACH_M) -> list[tuple[float, bool]]:
    """(axis parameter t, whether it is a device) of the joints (from `junction_points`) that sit beside a pipe
    axis: a pipe end within radius + reach_m of it, from an instance not in `skip` whose own axis crosses this
    one, passing within radius + aim_m of it (`aims_at`); a device's centre within radius + min(reach_m,
    device_reach_m) (a known tee, instance -1, counts as a joint but no device)."""
    c, d, _, _, r = axis
    out = []
    for inst_id, q, qd in joints:
        if inst_id in skip or (qd is not None and abs(float(qd @ d)) >= collinear_cos):
            continue
        s = float((q - c) @ d)
        off = float(np.linalg.norm((q - c) - s * d))
        if qd is None and off <= r + min(reach_m, device_reach_m):
            out.append((s, inst_id >= 0))
        elif qd is not None and off <= r + reach_m and aims_at(q, qd, c, d, r + aim_m):
            out.append((s, False))
    return out


def split_pipes_at_junctions(imap: InstanceMap, xyz: np.ndarray, *, reach_m: float = 0.15, end_margin_m: float = 0.15,
                             min_points: int = 10, joint_points: int = 5, device_piece_points: int = 5,
                             known_joints: list | None = None) -> list[tuple[int, int]]:
    """Cut pipe instances where another pipe branches off mid-run or a device sits on them (a tee, a drop to a
    sprinkler): a pipe segment runs from joint to joint, as an as-built model counts it. A joint counts when it
    lies within the pipe's radius + reach_m of its axis (a riser passing a hand's width beside a main is no tee on
    it) and comes from an instance of at least joint_points (a short drop kept from that many points is a tee);
    cut runs and their pieces have at least min_points, an end piece beyond a device at least device_piece_points
    (the stub between a valve and the wall it enters); known_joints are (3,) points where a run was found to branch
    before (`junction_points`). xyz (N, 3) metres. Returns (cut id, new id) pairs; the piece with most points
    keeps the old id, the others share its evidence."""
    joints = junction_points(imap, xyz, min_points=joint_points, known=known_joints)
    made: list[tuple[int, int]] = []
    for inst in list(imap.instances.values()):
        if inst.label != "pipe":
            continue
        idx = imap.points_of(inst.id)
        if len(idx) < 2 * min_points:
            continue
        p = xyz[idx]
        axis = pipe_axis(p)
        c, d, t0, t1, _ = axis
        hits = _joint_hits(axis, joints, {inst.id}, reach_m=reach_m)
        cuts = sorted(s for s, _ in hits if t0 + end_margin_m < s < t1 - end_margin_m)
        if not cuts:
            continue
        at_device = {s for s, device in hits if device}
        t = (p - c) @ d
        piece = np.searchsorted(np.asarray(cuts), t)
        counts = np.bincount(piece, minlength=len(cuts) + 1)
        keep = int(np.argmax(counts))
        for k in range(len(cuts) + 1):
            end_stub = k in (0, len(cuts)) and bool(set(cuts[max(0, k - 1):k + 1]) & at_device)
            if k == keep or counts[k] < (device_piece_points if end_stub else min_points):
                continue
            made.append((inst.id, imap.split_off(inst.id, idx[piece == k])))
    return made


def facing_spans(a: np.ndarray, b: np.ndarray) -> tuple[tuple, np.ndarray, np.ndarray]:
    """(`pipe_axis` of two collinear pipe fragments' (N, 3) and (M, 3) metre points together, then each one's axis
    parameters (N,) and (M,), the fragment lying first along the axis first)."""
    axis = pipe_axis(np.concatenate([a, b]))
    c, d = axis[0], axis[1]
    ta, tb = (a - c) @ d, (b - c) @ d
    return (axis, tb, ta) if ta.mean() > tb.mean() else (axis, ta, tb)


def joint_between(a: np.ndarray, b: np.ndarray, joints, skip: set[int], *, reach_m: float = 0.3,
                  slack_m: float = 0.15, spans: tuple | None = None) -> bool:
    """True when a joint (from `junction_points`) sits between two collinear pipe fragments' (N, 3) points:
    they are two segments of a run, not one pipe seen twice. spans: their `facing_spans`, when known."""
    axis, ta, tb = spans or facing_spans(a, b)
    lo, hi = sorted((float(ta.max()), float(tb.min())))
    mid_a, mid_b = 0.5 * float(ta.min() + ta.max()), 0.5 * float(tb.min() + tb.max())
    return any(max(lo - slack_m, mid_a) < s < min(hi + slack_m, mid_b)
               for s, _ in _joint_hits(axis, joints, skip, reach_m=reach_m))


def branch_in_gap(a: np.ndarray, b: np.ndarray, others: list[np.ndarray], *, slack_m: float = 0.03,
                  off_m: float = 0.03, touch_m: float = 0.05, reach_m: float = 0.15, min_points: int = 5,
                  max_len_m: float = 0.25, spans: tuple | None = None) -> bool:
    """True when a short pipe piece (others: (K, 3) point arrays, metres) leaves the stretch between two collinear
    fragments' (N, 3) and (M, 3) points: at least min_points of it lie along that stretch (slack_m past either
    facing end) farther than the run's radius + off_m from its axis and within its radius + reach_m, one of them
    within radius + touch_m (a pipe crossing a hand's width under the run leaves none), and it spans at most
    max_len_m along the axis (a parallel run passing by spans more). A drop or riser leaving the run where the
    scan did not see it, its own axis too short to fit, still makes a joint there. spans: the fragments'
    `facing_spans`, when known."""
    (c, d, _, _, r), ta, tb = spans or facing_spans(a, b)
    lo, hi = sorted((float(ta.max()), float(tb.min())))
    for q in others:
        if len(q) < min_points:
            continue
        t = (q - c) @ d
        if float(t.max() - t.min()) > max_len_m:
            continue
        radial = np.linalg.norm((q - c) - t[:, None] * d, axis=1)
        beside = (t > lo - slack_m) & (t < hi + slack_m) & (radial > r + off_m) & (radial <= r + reach_m)
        if int(beside.sum()) >= min_points and float(radial[beside].min()) <= r + touch_m:
            return True
    return False


COMPACT_SIZES_M = {"basin": 0.9, "urinal": 1.0, "light": 1.4, "vent": 0.8, "valve": 0.5, "sprinkler": 0.25}
"""Largest plausible extent (AABB diagonal, metres) of one fixture of each compact label."""


def fits_one(points: np.ndarray, size_m: float) -> bool:
    """True when (N, 3) metre points fit one fixture of size_m: the diagonal of their 2nd-98th percentile box (a
    few stray points of the wall behind do not count) is at most size_m."""
    lo, hi = np.percentile(points, [2.0, 98.0], axis=0)
    return float(np.linalg.norm(hi - lo)) <= size_m


COMPACT_GAPS_M = {"basin": 0.12}
"""Widest gap (metres) between two pieces of one fixture where 6 cm is too tight: a basin's rim and the bottom of
its bowl seen apart, the bowl's inside hidden from the views that saw them."""


def merge_compact_fragments(imap: InstanceMap, xyz: np.ndarray, *, sizes: dict[str, float] = COMPACT_SIZES_M,
                            gap_m: float = 0.06, gaps: dict[str, float] = COMPACT_GAPS_M,
                            sample: int = 1500) -> list[tuple[int, int]]:
    """Join touching same-label instances of compact fixtures (basin, urinal, light, ...) when together they still
    fit one fixture's size (the diagonal of their 2nd-98th percentile box, so that a few stray points of the wall
    behind do not count): the parts of one basin seen from different views. Touching is within gap_m, or the
    label's entry in `gaps`. xyz (N, 3) metres. Returns (kept id, absorbed id) pairs; the larger instance
    survives."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    merged: list[tuple[int, int]] = []
    changed = True
    while changed:
        changed = False
        groups: dict[str, list[int]] = {}
        for inst in imap.instances.values():
            if inst.label in sizes:
                groups.setdefault(inst.label, []).append(inst.id)
        for label, ids in groups.items():
            idx = {i: imap.points_of(i) for i in ids}
            order = sorted((i for i in ids if len(idx[i])), key=lambda i: -len(idx[i]))
            for a_pos, a in enumerate(order):
                pa = xyz[idx[a]]
                sa = pa[rng.choice(len(pa), sample, replace=False)] if len(pa) > sample else pa
                tree = None
                for b in order[a_pos + 1:]:
                    pb = xyz[idx[b]]
                    if not fits_one(np.concatenate([pa, pb]), sizes[label]):
                        continue
                    tree = tree or cKDTree(sa)
                    if float(tree.query(pb, k=1)[0].min()) > gaps.get(label, gap_m):
                        continue
                    _absorb(imap, a, b, idx[b])
                    merged.append((a, b))
                    changed = True
                    break
                if changed:
                    break
            if changed:
                break
    return merged


def join_sanitary_pieces(imap: InstanceMap, xyz: np.ndarray, *, labels: tuple[str, ...] = ("basin", "urinal"),
                         ratio: float = 0.34, gap_m: float = 0.06) -> list[tuple[int, int]]:
    """Join a small piece named one sanitary fixture (a basin) to the fixture of another sanitary label (a urinal)
    it touches: the rim or the bowl's edge of a urinal that a mask saw alone. The piece has under `ratio` of the
    fixture's points, comes within gap_m of it, and together they fit the fixture's size (`COMPACT_SIZES_M`, the
    diagonal of their 2nd-98th percentile box); smallest pieces first, each to the first such fixture. The piece
    brings its points, not its votes. xyz (N, 3) metres; returns (fixture id, piece id) pairs."""
    from scipy.spatial import cKDTree

    ids = [i for i, inst in imap.instances.items() if inst.label in labels]
    idx = {i: imap.points_of(i) for i in ids}
    joined: list[tuple[int, int]] = []
    for b in sorted((i for i in ids if len(idx[i])), key=lambda i: len(idx[i])):
        pb = xyz[idx[b]]
        for a in ids:
            host = imap.instances.get(a)
            if (a == b or host is None or host.label == imap.instances[b].label
                    or len(idx[b]) > ratio * len(idx[a])):
                continue
            if not fits_one(np.concatenate([xyz[idx[a]], pb]), COMPACT_SIZES_M[host.label]):
                continue
            if float(cKDTree(xyz[idx[a]]).query(pb, k=1)[0].min()) > gap_m:
                continue
            imap.owner[idx[b]] = a
            idx[a] = np.concatenate([idx[a], idx[b]])
            del imap.instances[b]
            joined.append((a, b))
            break
    return joined
