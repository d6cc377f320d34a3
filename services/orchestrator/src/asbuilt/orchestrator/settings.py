"""Orchestrator settings (env prefix ASBUILT_ORCHESTRATOR_) and the per-job loop settings a job's inputs may override."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_settings import SettingsConfigDict

from asbuilt.core.errors import InputError
from asbuilt.core.settings import ServiceSettings

DEFAULT_VOCABULARY = [
    "door", "window", "vent", "light", "urinal", "partition", "basin",
    "wall", "floor", "ceiling", "pipe", "valve", "sprinkler",
]

DEVICES = ("sprinkler", "valve")
"""Terminal devices: small enough to keep below min_instance_points when the VLM names them with confidence."""


class LoopSettings(BaseModel):
    """Knobs of the active perception loop; every field can be set per job in `inputs.loop` (or top-level)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_max: int = Field(5, ge=0, le=50, description="most operations per ambiguous target")
    coverage_threshold: float = Field(0.95, ge=0.0, le=1.0, description="share of block points in a recognised entity")
    mask_score_min: float = Field(0.7, ge=0.0, le=1.0)
    label_prob_min: float = Field(0.9, ge=0.0, le=1.0)
    image_width: int = Field(320, ge=16, le=4096)
    image_height: int = Field(240, ge=16, le=4096)
    fov_deg: float = Field(90.0, gt=5.0, lt=170.0)
    looks_around: int = Field(4, ge=1, le=16, description="initial looks per station around the horizon")
    looks_up: int = Field(0, ge=0, le=8, description="initial looks per station tilted toward the ceiling")
    max_stations: int = Field(2, ge=1, le=32, description="most camera stations for the initial looks (each room "
                                                        "out of sight of the others gets one first)")
    ceiling_looks: int = Field(4, ge=0, le=64, description="most initial looks straight up at the ceiling per "
                                                         "station (0: none)")
    views_per_station: int = Field(16, ge=1, le=1000, description="rendered views a job may spend per station of its "
                                                                "initial looks (a block of more rooms gets more)")
    max_views: int = Field(96, ge=1, le=1000, description="hard cap on rendered views per job")
    max_rounds: int = Field(8, ge=1, le=100, description="most reasoning rounds")
    render_normals: bool = Field(True, description="render per-Gaussian normals and send them to the segmenter")
    point_tol_m: float = Field(0.05, gt=0.0, description="depth tolerance (m) when assigning scan points to pixels")
    min_instance_points: int = Field(15, ge=1)
    min_device_points: int = Field(5, ge=3, description="fewest scan points of a terminal device (sprinkler, valve) "
                                                        "the VLM names with confidence (3 at least: its shape "
                                                        "descriptors need them); other instances need "
                                                        "min_instance_points")
    drop_head_probability: float = Field(0.75, ge=0.0, le=1.0,
                                         description="label probability of a head at the free end of a drop column "
                                                     "too thinly scanned for the VLM to name it (under "
                                                     "min_device_points), named by the drop it ends; flagged")
    recut_by_geometry: bool = Field(True, description="before each reasoning round, re-cut pipe instances into straight "
                                                      "joint-to-joint runs, partitions into single plates and unknown "
                                                      "instances into their fixtures, and hand points standing off "
                                                      "walls, floor and ceiling to the objects they belong to")
    max_ops_per_round: int = Field(12, ge=1)
    op_merge_m: float = Field(0.3, ge=0.0, description="operations of one round aimed closer than this (m) share one view")
    gap_voxel_m: float = Field(0.5, gt=0.0, description="voxel size for clustering uncovered scan points")
    min_gap_points: int = Field(30, ge=1)
    off_surface_prob_min: float = Field(0.75, ge=0.0, le=1.0,
                                        description="a cluster standing off a wall, floor or ceiling that the VLM "
                                                    "names with at least this probability is kept as that object "
                                                    "(flagged while below label_prob_min), else it goes back to "
                                                    "the surface")
    report_min_probability: float = Field(0.6, ge=0.0, le=1.0,
                                          description="flagged instances below this label probability are reported as 'unknown'")
    report_min_confidence: float = Field(0.45, ge=0.0, le=1.0,
                                         description="flagged instances whose label probability x mask score is below "
                                                     "this, and whose label probability is below label_prob_min, are "
                                                     "reported as 'unknown' (kept for review, not a detection)")
    valve_pipe_m: float = Field(0.1, ge=0.0, description="a 'valve' with no pipe point this close (m) contradicts "
                                                        "its label (a valve sits on a pipe): reported as 'unknown', "
                                                        "flagged")
    vlm_deadline_s: float = Field(60.0, gt=0.0)
    render_timeout_s: float = Field(120.0, gt=0.0)


LOOP_ALIASES = {"max_operations": "n_max", "label_probability_min": "label_prob_min", "coverage_min": "coverage_threshold"}
"""Names the gateway's execute body uses for loop settings."""


class SegmentInputs(BaseModel):
    """The OGC inputs of a `segment` job, validated."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scan: str = ""
    vocabulary: list[str] = Field(default_factory=lambda: list(DEFAULT_VOCABULARY))
    target_block: dict[str, tuple[float, float, float]] | None = None
    anchors: str | None = None
    seed: int | None = None
    loop: LoopSettings = Field(default_factory=LoopSettings)

    @model_validator(mode="before")
    @classmethod
    def _lift_loop_fields(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        if "anchors_path" in data:
            data["anchors"] = data.pop("anchors_path")
        for alias, name in LOOP_ALIASES.items():
            if alias in data:
                data[name] = data.pop(alias)
        loop = dict(data.pop("loop", None) or {})
        for name in LoopSettings.model_fields:
            if name in data:
                loop[name] = data.pop(name)
        data["loop"] = loop
        return data

    @model_validator(mode="after")
    def _check(self) -> "SegmentInputs":
        if not self.vocabulary or any(not isinstance(w, str) or not w.strip() for w in self.vocabulary):
            raise ValueError("vocabulary must be a non-empty list of words")
        if self.target_block is not None:
            lo, hi = self.target_block.get("min"), self.target_block.get("max")
            if lo is None or hi is None or len(lo) != 3 or len(hi) != 3 or any(a >= b for a, b in zip(lo, hi)):
                raise ValueError("target_block needs min and max of 3 numbers each with min < max")
        return self


def parse_inputs(inputs: dict[str, Any], defaults: LoopSettings | None = None) -> SegmentInputs:
    """Validate a job's inputs; InputError naming the problem when they do not fit."""
    data = dict(inputs)
    for alias, name in LOOP_ALIASES.items():
        if alias in data:
            data[name] = data.pop(alias)
    if defaults is not None:
        base = defaults.model_dump()
        loop = dict(data.pop("loop", None) or {})
        for name in LoopSettings.model_fields:
            if name in data:
                loop[name] = data.pop(name)
        data["loop"] = {**base, **loop}
    try:
        return SegmentInputs.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'inputs'}: {e['msg']}" for e in exc.errors())
        raise InputError(f"invalid segment inputs: {problems}") from exc


class OrchestratorSettings(ServiceSettings):
    """How the orchestrator runs; the loop defaults apply to jobs that do not override them."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_ORCHESTRATOR_", extra="ignore", populate_by_name=True)

    jobs_dir: str = Field("", description="where job folders without an out_dir go and checkpoints are scanned; default <data_dir>/jobs")
    max_concurrent_jobs: int = Field(1, ge=1, le=16)
    resume_on_start: bool = True
    image_width: int = Field(320, ge=16, le=4096)
    image_height: int = Field(240, ge=16, le=4096)
    fov_deg: float = Field(90.0, gt=5.0, lt=170.0)
    looks_around: int = Field(4, ge=1, le=16)
    looks_up: int = Field(0, ge=0, le=8)
    max_stations: int = Field(2, ge=1, le=32)
    ceiling_looks: int = Field(4, ge=0, le=64)
    views_per_station: int = Field(16, ge=1, le=1000)
    max_views: int = Field(96, ge=1, le=1000)
    n_max: int = Field(5, ge=0, le=50)
    coverage_threshold: float = Field(0.95, ge=0.0, le=1.0)

    def loop_defaults(self) -> LoopSettings:
        """The loop settings jobs start from."""
        return LoopSettings(
            image_width=self.image_width,
            image_height=self.image_height,
            fov_deg=self.fov_deg,
            looks_around=self.looks_around,
            looks_up=self.looks_up,
            max_stations=self.max_stations,
            ceiling_looks=self.ceiling_looks,
            views_per_station=self.views_per_station,
            max_views=self.max_views,
            n_max=self.n_max,
            coverage_threshold=self.coverage_threshold,
        )
