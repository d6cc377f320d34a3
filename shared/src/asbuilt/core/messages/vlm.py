"""Typed VLM tasks and answers; `VlmTask` is the union the broker queues, discriminated by `kind`.

Besides the bus models this module gives, per task kind, the JSON schema of the task, of the answer,
and of the JSON object a language model must return (`output_schema`, used for structured output),
plus `check_answer`, which rejects an answer that does not fit its task (ids not asked for, labels
outside the vocabulary) with ModelOutputError.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Field, TypeAdapter

from ..errors import InputError, ModelOutputError
from .base import Message, NDArray

UNKNOWN = "unknown"
"""The label for a mask that fits no vocabulary word; always allowed."""

DEFAULT_VOCABULARY = (
    "door", "window", "vent", "light", "urinal", "partition", "basin",
    "wall", "floor", "ceiling", "pipe", "valve", "sprinkler",
)

ROBOT_ACTIONS = ("rotate", "key_press", "tip_push", "hook_pull", "pinch_pull", "hook_turn", "foot_push", "plug_in", "unplug")
"""The robot's possible actions named in the instruction-parsing prompt (seed 001, Fig. 3.2)."""


class MaskLabel(Message):
    """Label of one numbered mask; `label` is a vocabulary word or 'unknown'."""

    mask_id: int
    label: str
    probability: float = Field(ge=0.0, le=1.0)


class LabelMasksTask(Message):
    """Set-of-marks labelling: image (H, W, 3) uint8 with numbered overlay; `features` per mask id.

    `features[mask_id]` is the dict of `asbuilt.core.features.segment_features` (3D geometry and
    appearance of the mask's back-projected points); a worker may use it, an image model reads it as text."""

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
    """Yes/no question about a region (x0, y0, x1, y1 pixels) of an image; `evidence` carries geometry.

    Evidence keys a worker understands (all optional): `check` ('continuity' | 'boundary' | 'structural'),
    `gap_m` (distance from the pipe end to the candidate, metres), `angle_deg` (angle between the two
    axes, degrees), `radius_ratio` (smaller / larger radius), `end_in_frame` (bool), `border_distance_px`
    (pixels from the projected end to the nearest image border), `wall_distance_m` (end point to the
    nearest wall plane, metres), `on_wall_plane` (bool), `distance_m` with `threshold_m` (generic test)."""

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
    """Pick the floorplan candidate (numbered on `floorplan`) that matches `view`; `color_map` names colours.

    `floorplan` (H, W, 3) and `view` (h, w, 3) uint8 RGB; `color_map` semantic category → colour name
    (seed 001, Tab. 2.1); `candidate_labels[id]` the semantics visible from candidate `id` on the plan,
    `view_labels` those detected in the view (used by workers without image understanding)."""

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
    text: str = Field(min_length=1)


class ParsedInstruction(Message):
    """The JSON of seed 001 Fig. 3.2 (keys and string-typed `location_context` as there), plus `action`."""

    prompt: str
    space: str = ""
    task_solving_sequence: list[str]
    location_context: Literal["true", "false"]
    spatial_relation: list[str]
    referent_object_hierarchy: list[str]
    acted_on_object: str
    acted_on_object_hierarchy: list[str]
    action: str = ""


class ParseInstructionAnswer(Message):
    """Parsed query: action, target object and part, and the contextual objects with their relations.

    `parsed` holds the keys of `ParsedInstruction`."""

    kind: Literal["parse_instruction"] = "parse_instruction"
    parsed: dict[str, Any]
    model: str


class InferTargetsTask(Message):
    """Infer which objects an implicit instruction refers to, from an object list with attributes.

    Each object is a dict with an int `id` and free attributes, e.g. `class`, `color`, `position`
    ([x, y, z] metres), `size` ([dx, dy, dz] metres)."""

    kind: Literal["infer_targets"] = "infer_targets"
    objects: list[dict[str, Any]]
    instruction: str = Field(min_length=1)


class InferTargetsAnswer(Message):
    """Target object ids (possibly none) and a short explanation."""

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
    """A task as sent to the broker or a worker, with its deadline in seconds (from receipt)."""

    task: VlmTask
    deadline_s: float = Field(default=60.0, gt=0.0)
    task_id: str = ""


class VlmResponse(Message):
    """One answer to one VlmRequest."""

    task_id: str = ""
    answer: VlmAnswer
    worker: str = ""
    attempts: int = 1
    cached: bool = False


class VlmBrokerStats(Message):
    """The broker's state now: queue, live workers with their tasks in flight, and counters since start."""

    instance: str
    queue_length: int
    queue_capacity: int
    workers: dict[str, int]
    submitted: int = 0
    answered: int = 0
    failed: int = 0
    busy: int = 0
    requeued: int = 0
    cache_hits: int = 0


TASKS: dict[str, type[Message]] = {
    "label_masks": LabelMasksTask,
    "verify": VerifyTask,
    "select_pose": SelectPoseTask,
    "parse_instruction": ParseInstructionTask,
    "infer_targets": InferTargetsTask,
}
ANSWERS: dict[str, type[Message]] = {
    "label_masks": LabelMasksAnswer,
    "verify": VerifyAnswer,
    "select_pose": SelectPoseAnswer,
    "parse_instruction": ParseInstructionAnswer,
    "infer_targets": InferTargetsAnswer,
}

_TASK_ADAPTER: TypeAdapter = TypeAdapter(VlmTask)
_ANSWER_ADAPTER: TypeAdapter = TypeAdapter(VlmAnswer)


def task_schema(kind: str | None = None) -> dict[str, Any]:
    """JSON schema of one task kind, or of the whole `VlmTask` union when `kind` is None."""
    if kind is None:
        return _TASK_ADAPTER.json_schema()
    return _model_for(TASKS, kind).model_json_schema()


def answer_schema(kind: str | None = None) -> dict[str, Any]:
    """JSON schema of one answer kind, or of the whole `VlmAnswer` union when `kind` is None."""
    if kind is None:
        return _ANSWER_ADAPTER.json_schema()
    return _model_for(ANSWERS, kind).model_json_schema()


def _model_for(table: dict[str, type[Message]], kind: str) -> type[Message]:
    if kind not in table:
        raise InputError(f"unknown VLM task kind {kind!r}; one of {', '.join(table)}")
    return table[kind]


def label_choices(vocabulary: list[str]) -> list[str]:
    """The labels a mask may get: the vocabulary (order kept, duplicates dropped) and 'unknown'."""
    out: list[str] = []
    for word in [*vocabulary, UNKNOWN]:
        w = word.strip().lower()
        if w and w not in out:
            out.append(w)
    return out


def output_schema(task: Message) -> dict[str, Any]:
    """JSON schema of the object a language model must return for `task` (ids and labels enumerated)."""
    if isinstance(task, LabelMasksTask):
        item = {
            "type": "object",
            "properties": {
                "mask_id": {"type": "integer", "enum": list(task.mask_ids)},
                "label": {"type": "string", "enum": label_choices(task.vocabulary)},
                "probability": {"type": "number", "minimum": 0.0, "maximum": 1.0},
            },
            "required": ["mask_id", "label", "probability"],
            "additionalProperties": False,
        }
        return {
            "type": "object",
            "properties": {"labels": {"type": "array", "items": item, "minItems": len(task.mask_ids), "maxItems": len(task.mask_ids)}},
            "required": ["labels"],
            "additionalProperties": False,
        }
    if isinstance(task, VerifyTask):
        return {
            "type": "object",
            "properties": {
                "answer": {"type": "boolean"},
                "probability": {"type": "number", "minimum": 0.0, "maximum": 1.0},
                "rationale": {"type": "string"},
            },
            "required": ["answer", "probability", "rationale"],
            "additionalProperties": False,
        }
    if isinstance(task, SelectPoseTask):
        return {
            "type": "object",
            "properties": {"selected_id": {"type": "integer", "enum": list(task.candidate_ids)}},
            "required": ["selected_id"],
            "additionalProperties": False,
        }
    if isinstance(task, ParseInstructionTask):
        strings = {"type": "array", "items": {"type": "string"}}
        return {
            "type": "object",
            "properties": {
                "prompt": {"type": "string"},
                "space": {"type": "string"},
                "task_solving_sequence": strings,
                "location_context": {"type": "string", "enum": ["true", "false"]},
                "spatial_relation": strings,
                "referent_object_hierarchy": strings,
                "acted_on_object": {"type": "string"},
                "acted_on_object_hierarchy": strings,
                "action": {"type": "string", "enum": [*ROBOT_ACTIONS, ""]},
            },
            "required": [
                "prompt", "space", "task_solving_sequence", "location_context", "spatial_relation",
                "referent_object_hierarchy", "acted_on_object", "acted_on_object_hierarchy",
            ],
            "additionalProperties": False,
        }
    if isinstance(task, InferTargetsTask):
        ids = sorted({_object_id(o) for o in task.objects})
        return {
            "type": "object",
            "properties": {
                "ids": {"type": "array", "items": {"type": "integer", "enum": ids} if ids else {"type": "integer"}, "uniqueItems": True},
                "explanation": {"type": "string"},
            },
            "required": ["ids", "explanation"],
            "additionalProperties": False,
        }
    raise InputError(f"not a VLM task: {type(task).__name__}")


def _object_id(obj: dict[str, Any]) -> int:
    if "id" not in obj:
        raise InputError(f"infer_targets object without an 'id': {obj!r}")
    try:
        return int(obj["id"])
    except (TypeError, ValueError) as exc:
        raise InputError(f"infer_targets object id {obj['id']!r} is not an integer") from exc


def validate_task(task: Message) -> None:
    """Raise InputError when a task cannot be answered as given (empty or duplicated ids, bad region)."""
    if isinstance(task, LabelMasksTask):
        if len(set(task.mask_ids)) != len(task.mask_ids):
            raise InputError("label_masks: mask_ids has duplicates")
        if not task.mask_ids:
            raise InputError("label_masks: no mask_ids to label")
        if not label_choices(task.vocabulary)[:-1]:
            raise InputError("label_masks: empty vocabulary")
        _check_image(task.image, "image")
    elif isinstance(task, VerifyTask):
        _check_image(task.image, "image")
        x0, y0, x1, y1 = task.region
        h, w = task.image.shape[:2]
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            raise InputError(f"verify: region {task.region} is not inside the {w}x{h} image")
    elif isinstance(task, SelectPoseTask):
        if not task.candidate_ids or len(set(task.candidate_ids)) != len(task.candidate_ids):
            raise InputError("select_pose: candidate_ids must be non-empty and distinct")
        _check_image(task.floorplan, "floorplan")
        _check_image(task.view, "view")
    elif isinstance(task, InferTargetsTask):
        ids = [_object_id(o) for o in task.objects]
        if len(set(ids)) != len(ids):
            raise InputError("infer_targets: object ids are not distinct")


def _check_image(img: Any, name: str) -> None:
    if getattr(img, "ndim", 0) != 3 or img.shape[2] != 3 or str(img.dtype) != "uint8" or img.shape[0] < 1 or img.shape[1] < 1:
        raise InputError(f"{name} must be an (H, W, 3) uint8 RGB array, got {getattr(img, 'shape', None)} {getattr(img, 'dtype', type(img).__name__)}")


def answer_from_output(task: Message, output: Any, model: str) -> Message:
    """Build the typed answer for `task` from a model's JSON object; ModelOutputError when it does not fit."""
    if not isinstance(output, dict):
        raise ModelOutputError(f"{task.kind}: model output is not a JSON object", detail={"output": repr(output)[:500]})
    try:
        if isinstance(task, LabelMasksTask):
            answer: Message = LabelMasksAnswer(labels=output.get("labels"), model=model)
        elif isinstance(task, VerifyTask):
            answer = VerifyAnswer(answer=output.get("answer"), probability=output.get("probability"), rationale=output.get("rationale", ""), model=model)
        elif isinstance(task, SelectPoseTask):
            answer = SelectPoseAnswer(selected_id=output.get("selected_id"), rationale=str(output.get("rationale", "")), model=model)
        elif isinstance(task, ParseInstructionTask):
            parsed = ParsedInstruction.model_validate(output)
            answer = ParseInstructionAnswer(parsed=parsed.model_dump(), model=model)
        elif isinstance(task, InferTargetsTask):
            answer = InferTargetsAnswer(ids=output.get("ids"), explanation=str(output.get("explanation", "")), model=model)
        else:
            raise InputError(f"not a VLM task: {type(task).__name__}")
    except (ModelOutputError, InputError):
        raise
    except Exception as exc:
        raise ModelOutputError(f"{task.kind}: model output does not fit the answer schema: {exc}", detail={"output": repr(output)[:500]}) from exc
    check_answer(task, answer)
    return answer


def check_answer(task: Message, answer: Message) -> None:
    """Raise ModelOutputError when `answer` is not a complete, in-range answer to `task`."""
    if getattr(answer, "kind", None) != getattr(task, "kind", None):
        raise ModelOutputError(f"answer kind {getattr(answer, 'kind', None)!r} for a {task.kind!r} task")
    if isinstance(task, LabelMasksTask):
        got = [lab.mask_id for lab in answer.labels]  # type: ignore[attr-defined]
        extra = sorted(set(got) - set(task.mask_ids))
        if extra:
            raise ModelOutputError(f"label_masks: labels for mask ids not asked for: {extra}")
        if len(set(got)) != len(got):
            raise ModelOutputError("label_masks: a mask id is labelled more than once")
        missing = sorted(set(task.mask_ids) - set(got))
        if missing:
            raise ModelOutputError(f"label_masks: no label for mask ids {missing}")
        allowed = set(label_choices(task.vocabulary))
        bad = sorted({lab.label for lab in answer.labels if lab.label.strip().lower() not in allowed})  # type: ignore[attr-defined]
        if bad:
            raise ModelOutputError(f"label_masks: labels outside the vocabulary: {bad}")
    elif isinstance(task, SelectPoseTask):
        if answer.selected_id not in task.candidate_ids:  # type: ignore[attr-defined]
            raise ModelOutputError(f"select_pose: selected id {answer.selected_id} is not a candidate {task.candidate_ids}")  # type: ignore[attr-defined]
    elif isinstance(task, InferTargetsTask):
        known = {_object_id(o) for o in task.objects}
        extra = sorted(set(answer.ids) - known)  # type: ignore[attr-defined]
        if extra:
            raise ModelOutputError(f"infer_targets: ids not in the object list: {extra}")
    elif isinstance(task, ParseInstructionTask):
        try:
            ParsedInstruction.model_validate(answer.parsed)  # type: ignore[attr-defined]
        except Exception as exc:
            raise ModelOutputError(f"parse_instruction: parsed query does not fit the schema: {exc}") from exc
