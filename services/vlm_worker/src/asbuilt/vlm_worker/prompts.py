"""Prompts for the model-backed backends, one per task kind, worded after the seed documents.

`build(task)` gives a `Prompt`: a system text, a user text, and the (H, W, 3) uint8 RGB images
that go with the user turn, in order. Model replies are parsed by `parse_json_reply`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from asbuilt.core.errors import InputError, ModelOutputError
from asbuilt.core.messages.vlm import (
    InferTargetsTask,
    LabelMasksTask,
    ParseInstructionTask,
    SelectPoseTask,
    VerifyTask,
    label_choices,
)

JSON_ONLY = "You must output only valid JSON."

LABEL_SYSTEM = (
    "You are a construction-site inspection assistant. You read rendered views of an as-built 3D capture "
    "in which class-agnostic segments are overlaid as numbered masks (set-of-marks), and you name the building "
    "element each numbered mask shows. " + JSON_ONLY
)
LABEL_USER = """The image is a rendered view of a construction site. Each segment is overlaid as a coloured mask with its ID number written on it.
Assign a semantic label to each of these mask IDs: {ids}.
Choose each label from this vocabulary: {vocabulary}. Use "unknown" when a mask fits none of them.
For each mask give the probability (0 to 1) that your label is correct; use a low probability when the mask is ambiguous, too small, or occluded.
3D geometry of each mask, measured from the back-projected point cloud (metres, z up):
{features}
Respond with a JSON object of the form {{"labels": [{{"mask_id": <int>, "label": "<vocabulary word>", "probability": <float>}}, ...]}} with exactly one entry per mask ID.
Do not include any additional commentary."""

VERIFY_SYSTEM = (
    "You are a construction-site inspection assistant verifying the topology of building services (pipes, "
    "their connections and terminations) in rendered views. " + JSON_ONLY
)
VERIFY_USER = """The image is a rendered view of a construction site; the region to inspect is outlined by a red rectangle (pixels x0={x0}, y0={y0}, x1={x1}, y1={y1}).
Question: {question}
Geometric evidence already measured (metres, degrees, pixels):
{evidence}
Answer the question from what you see in the image, using the evidence as a guide.
Respond with a JSON object {{"answer": <true|false>, "probability": <0..1, your confidence in the answer>, "rationale": "<one sentence>"}}.
Do not include any additional commentary."""

POSE_USER = """You are given two images:
- 1) A colored floorplan with candidate camera poses marked by arrows and numbered IDs.
- 2) The view image taken from the camera pose.

The colored floor plan image has rooms, windows and doors filled according to this color-semantic map:

```
{color_map_text}
```

Each candidate ID corresponds to a possible camera pose on the floorplan. Analyze the visual context and spatial layout to determine which candidate ID best matches the reference view image.
The candidate IDs are: {ids}.

Respond with a JSON object containing only the key "selected_id" with the integer ID of the chosen candidate.

Example:

```json
{{"selected_id": {example}}}
```

Do not include any additional commentary."""

PARSE_SYSTEM = (
    "You are an AI system that generates JSON instructions for a robot to interact with physical objects based on a "
    "natural language command. Your goal is to identify the object part to act on and the task-solving sequence. The "
    "robot's possible actions are [rotate, key_press, tip_push, hook_pull, pinch_pull, hook_turn, foot_push, plug_in, "
    "unplug]. Do NOT use rooms (e.g., bedroom, kitchen) as referents or in spatial relations. Only include concrete "
    "physical objects or furniture such as drawers, cabinets, TVs, lamps, etc. Keep the objects' adjectives that "
    "describe the object's properties [color, material, texture, shape] if there are any, such as blue chair, leather "
    "couch, wooden door, etc. Spatial relations and object hierarchies must be **between manipulable or visible objects "
    "only**, not rooms or spaces. You must output only valid JSON."
)
PARSE_USER = """How do I {query}?
Respond with only the JSON in the following format:
{{
"prompt": "original natural language prompt",
"space": "room or space (e.g., *bedroom*, *kitchen*, *bathroom*) where the object is located, if mentioned",
"task_solving_sequence": "a list of strings with the description of what I have to do to accomplish the task described by the prompt, subdivided into subtasks",
"location_context": "'true' if any location information is present (but not involving rooms); 'false' otherwise. Output as a string",
"spatial_relation": "if 'location_context' is 'true', give a chain of spatial relations ONLY between physical objects (e.g., [*Cabinet* is under the *TV*]). Otherwise, give an empty list",
"referent_object_hierarchy": "list of physical objects used to locate the acted-on part (excluding rooms)",
"acted_on_object": "the specific part to act on (e.g., *handle*, *button*, *knob*)",
"acted_on_object_hierarchy": "list of objects from top-level to the specific part. The low-level object must be a physical part of the high-level object (e.g., [*black cabinet*, *handle*]). Do NOT include objects that are merely adjacent, nearby, or spatially related.",
"action": "one of the robot's possible actions that acts on the part"
}}"""

INFER_SYSTEM = "You are a helpful assistant that reasons about objects in a 3D scene. " + JSON_ONLY
INFER_USER = """The followings are some objects and their attribute information: {objects}. Here is now a language instruction: "{instruction}". Find objects and their IDs that match the instruction based on the above object information. Let's think step by step. Finally, write a brief sentence to summarize.
Respond with a JSON object {{"ids": [<object IDs that match; empty if none>], "explanation": "<your reasoning and the summary sentence>"}}."""


@dataclass(frozen=True)
class Prompt:
    """One chat turn for a model: system text, user text, and RGB images (H, W, 3) uint8 in order."""

    system: str
    user: str
    images: list[np.ndarray] = field(default_factory=list)


def _features_text(features: dict[int, dict[str, Any]], ids: list[int]) -> str:
    keys = (
        "extent", "orientation", "height_above_floor_m", "top_above_floor_m", "below_ceiling_m", "planarity",
        "linearity", "cylindricity", "cylinder_radius_m", "touches_floor", "touches_ceiling", "touches_wall",
        "on_wall_plane", "touches_pipe", "color_rgb",
    )
    lines = []
    for i in ids:
        f = features.get(i)
        if not f:
            continue
        short = {k: (round(v, 3) if isinstance(v, float) else [round(x, 3) for x in v] if isinstance(v, list) else v) for k, v in f.items() if k in keys}
        lines.append(f"mask {i}: {json.dumps(short)}")
    return "\n".join(lines) if lines else "(none measured)"


def outline(image: np.ndarray, region: tuple[int, int, int, int]) -> np.ndarray:
    """A copy of the (H, W, 3) RGB image with `region` (x0, y0, x1, y1) outlined in red."""
    img = np.ascontiguousarray(image).copy()
    x0, y0, x1, y1 = region
    t = max(2, round(min(img.shape[:2]) / 200))
    cv2.rectangle(img, (int(x0), int(y0)), (int(x1) - 1, int(y1) - 1), (255, 0, 0), t)
    return img


def build(task: Any) -> Prompt:
    """The prompt for one task."""
    if isinstance(task, LabelMasksTask):
        user = LABEL_USER.format(
            ids=", ".join(map(str, task.mask_ids)),
            vocabulary=", ".join(label_choices(task.vocabulary)),
            features=_features_text(task.features, task.mask_ids),
        )
        return Prompt(LABEL_SYSTEM, user, [task.image])
    if isinstance(task, VerifyTask):
        x0, y0, x1, y1 = task.region
        user = VERIFY_USER.format(x0=x0, y0=y0, x1=x1, y1=y1, question=task.question, evidence=json.dumps(task.evidence, default=str) or "{}")
        return Prompt(VERIFY_SYSTEM, user, [outline(task.image, task.region)])
    if isinstance(task, SelectPoseTask):
        cmap = "\n".join(f"{k}: {v}" for k, v in task.color_map.items()) or "(no colour map given)"
        user = POSE_USER.format(color_map_text=cmap, ids=", ".join(map(str, task.candidate_ids)), example=task.candidate_ids[0])
        return Prompt("", user, [task.floorplan, task.view])
    if isinstance(task, ParseInstructionTask):
        query = task.text.strip().rstrip("?.!")
        query = query[0].lower() + query[1:] if query else query
        return Prompt(PARSE_SYSTEM, PARSE_USER.format(query=query), [])
    if isinstance(task, InferTargetsTask):
        objs = ", ".join(json.dumps(o, default=str) for o in task.objects) or "(no objects)"
        return Prompt(INFER_SYSTEM, INFER_USER.format(objects=objs, instruction=task.instruction), [])
    raise InputError(f"no prompt for {type(task).__name__}")


def png_bytes(image: np.ndarray, max_side_px: int) -> bytes:
    """PNG of an (H, W, 3) uint8 RGB image, shrunk so its longer side is at most `max_side_px`."""
    img = np.ascontiguousarray(image)
    h, w = img.shape[:2]
    scale = max_side_px / max(h, w)
    if scale < 1.0:
        img = cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise InputError("image could not be encoded as PNG")
    return buf.tobytes()


_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.DOTALL)


def parse_json_reply(text: str) -> Any:
    """The JSON value in a model's reply (bare, or in one ```json fence); ModelOutputError otherwise."""
    if not isinstance(text, str) or not text.strip():
        raise ModelOutputError("model returned no text")
    body = text.strip()
    m = _FENCE.search(body)
    if m and not body.startswith("{"):
        body = m.group(1).strip()
    try:
        return json.loads(body)
    except json.JSONDecodeError as exc:
        raise ModelOutputError(f"model output is not valid JSON ({exc.msg} at char {exc.pos})", detail={"output": text[:500]}) from exc
