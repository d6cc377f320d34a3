"""Every VLM task and answer round-trips through the msgpack codec and JSON, and fits its exported JSON schema."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from asbuilt.core import codec
from asbuilt.core.errors import InputError, ModelOutputError
from asbuilt.core.messages.vlm import (
    ANSWERS,
    TASKS,
    InferTargetsAnswer,
    InferTargetsTask,
    LabelMasksAnswer,
    LabelMasksTask,
    MaskLabel,
    ParseInstructionAnswer,
    ParseInstructionTask,
    SelectPoseAnswer,
    SelectPoseTask,
    VerifyAnswer,
    VerifyTask,
    VlmRequest,
    VlmResponse,
    answer_from_output,
    answer_schema,
    check_answer,
    output_schema,
    task_schema,
    validate_task,
)

RNG = np.random.default_rng(7)
IMG = RNG.integers(0, 255, (24, 32, 3), dtype=np.uint8)

TASK_EXAMPLES = [
    LabelMasksTask(image=IMG, mask_ids=[1, 2], vocabulary=["door", "pipe"], features={1: {"extent": [2.0, 0.9, 0.01], "touches_floor": True}, 2: {}}),
    VerifyTask(image=IMG, region=(2, 3, 20, 22), question="Does pipe 2 connect to pipe 1?", evidence={"check": "continuity", "gap_m": 0.02}),
    SelectPoseTask(floorplan=IMG, view=IMG[:10], candidate_ids=[3, 5], color_map={"kitchen": "Green"}, candidate_labels={3: ["kitchen"]}, view_labels=["kitchen"]),
    ParseInstructionTask(text="Open the valve next to the pump"),
    InferTargetsTask(objects=[{"id": 1, "class": "sink", "color": "white"}], instruction="Fixtures used for hygiene"),
]
ANSWER_EXAMPLES = [
    LabelMasksAnswer(labels=[MaskLabel(mask_id=1, label="door", probability=0.95), MaskLabel(mask_id=2, label="unknown", probability=0.3)], model="m"),
    VerifyAnswer(answer=True, probability=0.9, rationale="gap 0.02 m", model="m"),
    SelectPoseAnswer(selected_id=3, rationale="", model="m"),
    ParseInstructionAnswer(
        parsed={
            "prompt": "Open the valve", "space": "", "task_solving_sequence": ["locate the valve"], "location_context": "false",
            "spatial_relation": [], "referent_object_hierarchy": [], "acted_on_object": "handwheel",
            "acted_on_object_hierarchy": ["valve", "handwheel"], "action": "rotate",
        },
        model="m",
    ),
    InferTargetsAnswer(ids=[1], explanation="white sink", model="m"),
]


def _same(a, b) -> bool:
    return json.dumps(a.model_dump(mode="json"), sort_keys=True) == json.dumps(b.model_dump(mode="json"), sort_keys=True)


@pytest.mark.parametrize("task", TASK_EXAMPLES, ids=lambda t: t.kind)
def test_task_round_trips_codec_json_and_schema(task):
    back = codec.decode_model(codec.encode_model(VlmRequest(task=task, task_id="t")), VlmRequest).task
    assert type(back) is type(task) and _same(back, task)
    for name in ("image", "floorplan", "view"):
        if hasattr(task, name):
            assert np.array_equal(getattr(back, name), getattr(task, name)) and getattr(back, name).dtype == np.uint8
    as_json = json.loads(task.model_dump_json())
    jsonschema.validate(as_json, task_schema(task.kind))
    jsonschema.validate(as_json, task_schema())
    assert _same(type(task).model_validate(as_json), task)


@pytest.mark.parametrize("answer", ANSWER_EXAMPLES, ids=lambda a: a.kind)
def test_answer_round_trips_codec_json_and_schema(answer):
    back = codec.decode_model(codec.encode_model(VlmResponse(answer=answer, worker="w")), VlmResponse).answer
    assert type(back) is type(answer) and _same(back, answer)
    as_json = json.loads(answer.model_dump_json())
    jsonschema.validate(as_json, answer_schema(answer.kind))
    jsonschema.validate(as_json, answer_schema())


@pytest.mark.parametrize("pair", list(zip(TASK_EXAMPLES, ANSWER_EXAMPLES)), ids=lambda p: p[0].kind)
def test_model_output_schema_accepts_a_valid_answer_and_rebuilds_it(pair):
    task, answer = pair
    output = {k: v for k, v in answer.model_dump(mode="json").items() if k not in ("kind", "model")}
    if task.kind == "parse_instruction":
        output = output["parsed"]
    if task.kind == "select_pose":
        output.pop("rationale")
    jsonschema.validate(output, output_schema(task))
    assert _same(answer_from_output(task, output, "m"), answer.model_copy(update={"rationale": ""}) if task.kind == "select_pose" else answer)


def test_schema_tables_cover_every_kind():
    assert set(TASKS) == set(ANSWERS) == {t.kind for t in TASK_EXAMPLES}
    for kind in TASKS:
        assert task_schema(kind)["properties"]["kind"]["const"] == kind
    with pytest.raises(InputError, match="unknown VLM task kind"):
        task_schema("describe")


def test_answers_that_do_not_fit_the_task_are_model_output_errors():
    task = TASK_EXAMPLES[0]
    with pytest.raises(ModelOutputError, match="not asked for"):
        answer_from_output(task, {"labels": [{"mask_id": 1, "label": "door", "probability": 0.9}, {"mask_id": 9, "label": "door", "probability": 0.9}]}, "m")
    with pytest.raises(ModelOutputError, match="no label for mask ids"):
        answer_from_output(task, {"labels": [{"mask_id": 1, "label": "door", "probability": 0.9}]}, "m")
    with pytest.raises(ModelOutputError, match="outside the vocabulary"):
        answer_from_output(task, {"labels": [{"mask_id": 1, "label": "window", "probability": 0.9}, {"mask_id": 2, "label": "pipe", "probability": 0.5}]}, "m")
    with pytest.raises(ModelOutputError, match="answer schema"):
        answer_from_output(task, {"labels": [{"mask_id": 1, "label": "door", "probability": 1.7}, {"mask_id": 2, "label": "pipe", "probability": 0.5}]}, "m")
    with pytest.raises(ModelOutputError, match="not a candidate"):
        answer_from_output(TASK_EXAMPLES[2], {"selected_id": 4}, "m")
    with pytest.raises(ModelOutputError, match="not in the object list"):
        answer_from_output(TASK_EXAMPLES[4], {"ids": [1, 2], "explanation": ""}, "m")
    with pytest.raises(ModelOutputError, match="schema"):
        answer_from_output(TASK_EXAMPLES[3], {"prompt": "x"}, "m")
    with pytest.raises(ModelOutputError, match="not a JSON object"):
        answer_from_output(task, ["door"], "m")
    with pytest.raises(ModelOutputError, match="kind"):
        check_answer(task, ANSWER_EXAMPLES[1])


def test_unanswerable_tasks_are_input_errors():
    with pytest.raises(InputError, match="duplicates"):
        validate_task(LabelMasksTask(image=IMG, mask_ids=[1, 1], vocabulary=["door"]))
    with pytest.raises(InputError, match="not inside"):
        validate_task(VerifyTask(image=IMG, region=(0, 0, 40, 10), question="?"))
    with pytest.raises(InputError, match=r"\(H, W, 3\) uint8"):
        validate_task(LabelMasksTask(image=IMG[..., 0], mask_ids=[1], vocabulary=["door"]))
    with pytest.raises(InputError, match="not distinct"):
        validate_task(InferTargetsTask(objects=[{"id": 1}, {"id": 1}], instruction="x"))
