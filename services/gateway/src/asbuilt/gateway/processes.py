"""The processes the gateway offers and the validated inputs of each (OGC API - Processes execute bodies)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, model_validator

DEFAULT_VOCABULARY = [
    "door", "window", "vent", "light", "urinal", "partition", "basin",
    "wall", "floor", "ceiling", "pipe", "valve", "sprinkler",
]

NOT_YET = {"localise": "floorplan localisation", "query": "functional queries", "fuse": "RGB-D fusion"}
"""Processes in the contract that are not offered yet (answered 501)."""

Term = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=64)]
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)]


class Block(BaseModel):
    """An axis-aligned box in cloud coordinates, metres."""

    model_config = ConfigDict(extra="forbid")
    min: tuple[Coord, Coord, Coord]
    max: tuple[Coord, Coord, Coord]

    @model_validator(mode="after")
    def _ordered(self) -> "Block":
        if any(lo >= hi for lo, hi in zip(self.min, self.max)):
            raise ValueError("target_block.min must be below target_block.max on every axis")
        return self


class SegmentInputs(BaseModel):
    """Inputs of the segment process; only `scan` is required."""

    model_config = ConfigDict(extra="forbid")
    scan: Annotated[str, StringConstraints(min_length=1, max_length=128)]
    vocabulary: list[Term] | None = Field(None, min_length=1, max_length=128, description="class names; default: the standard 13")
    target_block: Block | None = Field(None, description="region to segment; default: the whole cloud's bounding box")
    max_operations: int | None = Field(None, ge=0, le=50, description="camera operations per ambiguous target (N_max, default 5)")
    mask_score_min: float | None = Field(None, ge=0, le=1, description="masks below this score are ambiguous (default 0.7)")
    label_probability_min: float | None = Field(None, ge=0, le=1, description="labels below this are ambiguous (default 0.9)")
    coverage_min: float | None = Field(None, ge=0, le=1, description="share of block points that must be recognised to stop")
    max_views: int | None = Field(None, ge=1, le=10000, description="upper bound on rendered views")
    seed: int | None = Field(None, ge=0, le=2**31 - 1)

    @model_validator(mode="after")
    def _unique(self) -> "SegmentInputs":
        if self.vocabulary is not None and len({v.lower() for v in self.vocabulary}) != len(self.vocabulary):
            raise ValueError("vocabulary has duplicate terms")
        return self

    def for_orchestrator(self) -> dict[str, Any]:
        """The inputs as sent on JOB_SUBMIT: unset settings left out, vocabulary defaulted."""
        out = self.model_dump(exclude_none=True)
        out.setdefault("vocabulary", list(DEFAULT_VOCABULARY))
        return out


class ExecuteRequest(BaseModel):
    """OGC execute body."""

    model_config = ConfigDict(extra="forbid")
    inputs: SegmentInputs
    outputs: dict[str, Any] | None = None
    response: Literal["document", "raw"] | None = None
    subscriber: dict[str, Any] | None = None


def describe_segment() -> dict:
    """OGC process description of `segment`."""
    schema = SegmentInputs.model_json_schema()
    return {
        "id": "segment",
        "title": "Segment an as-built scan into building elements",
        "description": (
            "Active perception loop: align the splat to the cloud, render views, segment, label with the VLM, "
            "lift onto the cloud, check the scene graph, move the camera to resolve doubts, flag what stays open."
        ),
        "version": "0.1.0",
        "jobControlOptions": ["async-execute", "dismiss"],
        "outputTransmission": ["reference"],
        "inputs": {
            name: {"title": name, "schema": prop, "minOccurs": 1 if name in schema.get("required", []) else 0}
            for name, prop in schema["properties"].items()
        },
        "outputs": {
            name: {"title": name, "schema": {"type": "string", "contentMediaType": media}}
            for name, media in RESULT_MEDIA.items()
        },
        "links": [{"href": "/v1/processes/segment/execution", "rel": "http://www.opengis.net/def/rel/ogc/1.0/execute",
                   "type": "application/json"}],
    }


RESULT_MEDIA = {
    "labelled.ply": "application/octet-stream",
    "segments.json": "application/json",
    "scene_graph.json": "application/json",
    "trace.json": "application/json",
    "alignment.json": "application/json",
    "report.html": "text/html",
    "model.ifc": "application/x-step",
    "review.bcf": "application/zip",
}
