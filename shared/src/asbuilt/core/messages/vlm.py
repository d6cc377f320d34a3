"""Typed VLM tasks and answers; `VlmTask` is the union the broker queues, discriminated by `kind`."""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Field

from .base import Message, NDArray


class MaskLabel(Message):
    """Label of one numbered mask; `label` is a vocabulary word or 'unknown'."""

    mask_id: int
    label: str
    probability: float = Field(ge=0.0, le=1.0)


class LabelMasksTask(Message):
    """Set-of-marks labelling: image (H, W, 3) uint8 with numbered overlay; `features` per mask id (3D geometry)."""

    kind: Literal["label_masks"] = "label_masks"
    image: NDArray
    mask_ids: list[int]
    vocabulary: list[str]
    features: dict[int, dict[str, Any]] = Field(default_factory=dict)


class LabelMasksAnswer(Message):
    """Labels for each requested mask id."""

    kind: Literal["label_masks"] = "label_masks"
    labels: list[MaskLabel]
    model: str


class VerifyTask(Message):
    """Yes/no question about a region (x0, y0, x1, y1 pixels) of an image; `evidence` carries geometry."""

    kind: Literal["verify"] = "verify"
    image: NDArray
    region: tuple[int, int, int, int]
    question: str
    evidence: dict[str, Any] = Field(default_factory=dict)


class VerifyAnswer(Message):
    """Answer to a verification question."""

    kind: Literal["verify"] = "verify"
    answer: bool
    probability: float = Field(ge=0.0, le=1.0)
    rationale: str
    model: str


class SelectPoseTask(Message):
    """Pick the floorplan candidate (numbered on `floorplan`) that matches `view`; `color_map` names colours."""

    kind: Literal["select_pose"] = "select_pose"
    floorplan: NDArray
    view: NDArray
    candidate_ids: list[int]
    color_map: dict[str, str] = Field(default_factory=dict)
    candidate_labels: dict[int, list[str]] = Field(default_factory=dict)
    view_labels: list[str] = Field(default_factory=list)


class SelectPoseAnswer(Message):
    """The chosen candidate."""

    kind: Literal["select_pose"] = "select_pose"
    selected_id: int
    rationale: str = ""
    model: str


class ParseInstructionTask(Message):
    """Turn a task description into the structured query of the functional-segmentation method."""

    kind: Literal["parse_instruction"] = "parse_instruction"
    text: str


class ParseInstructionAnswer(Message):
    """Parsed query: action, target object and part, and the contextual objects with their relations."""

    kind: Literal["parse_instruction"] = "parse_instruction"
    parsed: dict[str, Any]
    model: str


class InferTargetsTask(Message):
    """Infer which objects an implicit instruction refers to, from an object list with attributes."""

    kind: Literal["infer_targets"] = "infer_targets"
    objects: list[dict[str, Any]]
    instruction: str


class InferTargetsAnswer(Message):
    """Target object ids and a short explanation."""

    kind: Literal["infer_targets"] = "infer_targets"
    ids: list[int]
    explanation: str
    model: str


VlmTask = Annotated[
    Union[LabelMasksTask, VerifyTask, SelectPoseTask, ParseInstructionTask, InferTargetsTask],
    Field(discriminator="kind"),
]
VlmAnswer = Annotated[
    Union[LabelMasksAnswer, VerifyAnswer, SelectPoseAnswer, ParseInstructionAnswer, InferTargetsAnswer],
    Field(discriminator="kind"),
]


class VlmRequest(Message):
    """A task as sent to the broker or a worker, with its deadline in seconds."""

    task: VlmTask
    deadline_s: float = 60.0
    task_id: str = ""


class VlmResponse(Message):
    """One answer to one VlmRequest."""

    task_id: str = ""
    answer: VlmAnswer
    worker: str = ""
    attempts: int = 1
    cached: bool = False
