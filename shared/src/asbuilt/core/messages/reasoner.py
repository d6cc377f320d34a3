"""Reasoner request and result: instances in, scene graph, checks, verify questions, hypotheses and operations out.

How the orchestrator uses them (one round of the active perception loop):

1. Send `ReasonRequest` with every current instance (label, probability, mask score, its points in metres and
   how it appears in each view), the `cameras` of those views and the `site` context.
2. Read `ReasonResult`: `graph` (nodes with primitives, edges with evidence), `ends` (every pipe end and whether
   it is explained), `questions` (yes/no questions the VLM must answer; send each as a `VerifyTask` on the image
   of `questions[i].view_id` cropped to `region`, or on the view made by the operation named in
   `after_operation`), `hypotheses`, `operations` (focus / orbit / pan for the Operation Module) and `steps`
   (the human-readable trace of every check).
3. Put each VLM answer into `verified[question.id]` and call again with the same instances: the chain concludes
   the ends that waited on those questions. Question ids are stable across rounds while instance ids are.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from .base import Message, NDArray
from .camera import Camera
from .graph import SceneGraph

Vec3 = tuple[float, float, float]


class SiteContext(Message):
    """What is known about the site: floor and ceiling heights (world z, metres) and the target block AABB."""

    floor_z: float | None = None
    ceiling_z: float | None = None
    block_min: Vec3 | None = None
    block_max: Vec3 | None = None

    @model_validator(mode="after")
    def _check(self) -> "SiteContext":
        if (self.block_min is None) != (self.block_max is None):
            raise ValueError("site block_min and block_max must be given together")
        if self.block_min is not None and any(a >= b for a, b in zip(self.block_min, self.block_max)):
            raise ValueError(f"site block_min {self.block_min} must be below block_max {self.block_max} on every axis")
        if self.floor_z is not None and self.ceiling_z is not None and self.floor_z >= self.ceiling_z:
            raise ValueError(f"site floor_z {self.floor_z} must be below ceiling_z {self.ceiling_z}")
        return self


class InstanceView(Message):
    """How one instance's mask appears in one view.

    `view_id` indexes `ReasonRequest.cameras`; `bbox` is the mask's (x0, y0, x1, y1) pixel box (x1, y1 exclusive);
    `touches_border` is true when the mask reaches the frame edge (truncated observation); `pixels` its area."""

    view_id: int = Field(ge=0)
    mask_score: float = Field(ge=0.0, le=1.0)
    bbox: tuple[int, int, int, int]
    touches_border: bool = False
    pixels: int = Field(default=0, ge=0)


class InstanceInput(Message):
    """One instance as the orchestrator currently knows it.

    `points` (M, 3) float metres: the scan points assigned to it (subsampled is fine; M may be 0);
    `mask_score` the instance's kept mask score in 0..1 (e.g. the best over its views);
    `label_probability` the VLM's probability of `label`; `views` the views in which it was segmented."""

    id: int = Field(ge=0)
    label: str
    label_probability: float = Field(ge=0.0, le=1.0)
    mask_score: float = Field(ge=0.0, le=1.0)
    points: NDArray
    views: list[InstanceView] = Field(default_factory=list)

    @field_validator("points")
    @classmethod
    def _points(cls, v: np.ndarray) -> np.ndarray:
        arr = np.asarray(v)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"points must be (M, 3) metres, got shape {arr.shape}")
        if not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"points must be numeric, got dtype {arr.dtype}")
        if not np.isfinite(arr).all():
            raise ValueError("points must be finite (no NaN or inf)")
        return arr


class ReasonRequest(Message):
    """Instances to reason about, the cameras of their views, the site, and VLM answers from earlier rounds.

    `verified` maps a `VerifyQuestion.id` to the VLM's yes/no answer; unknown ids are ignored.
    `job_id` only labels log lines."""

    instances: list[InstanceInput]
    cameras: list[Camera] = Field(default_factory=list)
    site: SiteContext = Field(default_factory=SiteContext)
    verified: dict[str, bool] = Field(default_factory=dict)
    job_id: str = ""

    @model_validator(mode="after")
    def _check(self) -> "ReasonRequest":
        ids = [i.id for i in self.instances]
        if len(ids) != len(set(ids)):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise ValueError(f"instance ids must be unique; repeated: {dup}")
        for inst in self.instances:
            for view in inst.views:
                if view.view_id >= len(self.cameras):
                    raise ValueError(
                        f"instance {inst.id} names view {view.view_id} but only {len(self.cameras)} cameras were sent"
                    )
        return self


CheckResult = Literal["positive", "negative", "pending", "skipped", "info"]


class CheckStep(Message):
    """One check of the reasoning, for the trace: what was checked, on what, with which inputs, and why."""

    check: str
    subject: str
    inputs: dict[str, Any] = Field(default_factory=dict)
    result: CheckResult
    reason: str


class VerifyQuestion(Message):
    """A yes/no question the VLM must answer to confirm what the geometry proposes.

    `view_id` the view to ask it on (None when `after_operation` names the operation whose new view it needs);
    `region` (x0, y0, x1, y1) pixels around `point` in that view; `evidence` the geometry behind it."""

    id: str
    check: Literal["continuity", "structural", "terminal"]
    question: str
    instance_ids: list[int]
    point: Vec3
    view_id: int | None = None
    region: tuple[int, int, int, int] | None = None
    after_operation: str | None = None
    evidence: dict[str, Any] = Field(default_factory=dict)


class PipeEnd(Message):
    """One end of a pipe (end 0 at the start of its axis, 1 at its end) and how the chain explained it.

    `status`: connected | terminated | capped (has a graph edge), explained (a chain check explained it),
    pending (waits for a VLM answer), unexplained (hypothesis issued or rejected); `review` true when only a
    person can settle it."""

    instance_id: int
    end: Literal[0, 1]
    point: Vec3
    direction: Vec3
    status: Literal["connected", "terminated", "capped", "explained", "pending", "unexplained"]
    explanation: str = ""
    review: bool = False


class Ambiguity(Message):
    """An instance whose mask score or label probability is below its threshold, and what to do about it."""

    instance_id: int
    reasons: list[str]
    action: Literal["focus", "orbit"]


class Hypothesis(Message):
    """A human-readable hypothesis about what is wrong or missing, with its evidence.

    `status`: open (an operation and a question test it), confirmed / rejected (by a VLM answer)."""

    id: str
    kind: Literal["missing_terminal"]
    instance_id: int
    end: int | None = None
    point: Vec3
    text: str
    status: Literal["open", "confirmed", "rejected"] = "open"
    question_id: str | None = None
    evidence: dict[str, Any] = Field(default_factory=dict)


class Operation(Message):
    """A camera operation for the Operation Module.

    focus: move toward `target` with the optical axis through it until a sphere of `radius_m` fills the view
    (`direction`, when set, is the pipe's outward direction at the end: a hint for the approach side);
    orbit: rotate around `target` (the centroid) about `direction` (world up) by `angle_deg` steps, keeping
    `radius_m` in view; pan: translate the camera by `distance_m` along `direction` (unit, world) and look at
    `target`. `target_key` names what it resolves (e.g. "end:3:1", "instance:3") so the caller can cap the
    operations per target (N_max); `view_id` the view that triggered it; lower `priority` first."""

    id: str
    kind: Literal["focus", "orbit", "pan"]
    target_key: str
    instance_id: int
    target: Vec3
    radius_m: float = Field(gt=0.0)
    direction: Vec3 | None = None
    distance_m: float = 0.0
    angle_deg: float = 0.0
    view_id: int | None = None
    priority: int = 0
    reason: str


class ReasonResult(Message):
    """Everything one reasoning round found.

    `consistent` is true when no pipe end is pending or unexplained; `confident` when no instance is ambiguous.
    The remaining stop criterion (coverage of the target block) is the caller's."""

    graph: SceneGraph
    ends: list[PipeEnd] = Field(default_factory=list)
    ambiguous: list[Ambiguity] = Field(default_factory=list)
    questions: list[VerifyQuestion] = Field(default_factory=list)
    hypotheses: list[Hypothesis] = Field(default_factory=list)
    operations: list[Operation] = Field(default_factory=list)
    steps: list[CheckStep] = Field(default_factory=list)
    consistent: bool
    confident: bool
    elapsed_ms: float = 0.0
