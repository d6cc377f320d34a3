"""Settings of the reasoner service (env prefix ASBUILT_REASONER_): thresholds, tolerances and label roles."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator, model_validator
from pydantic_settings import NoDecode, SettingsConfigDict

from asbuilt.core.settings import ServiceSettings

Words = Annotated[list[str], NoDecode]


class ReasonerSettings(ServiceSettings):
    """Ambiguity thresholds, fitting and relation tolerances (metres, degrees) and which labels play which role.

    Label lists are comma-separated words; a label matches a word when it equals it or ends with it
    ("water pipe" is a pipe, "concrete wall" a wall)."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_REASONER_", extra="ignore")

    mask_score_min: float = Field(0.7, ge=0.0, le=1.0)
    label_prob_min: float = Field(0.9, ge=0.0, le=1.0)

    ransac_iterations: int = Field(256, ge=8)
    plane_inlier_m: float = Field(0.02, gt=0.0)
    cylinder_inlier_m: float = Field(0.01, gt=0.0)
    min_plane_points: int = Field(10, ge=3)
    min_cylinder_points: int = Field(12, ge=6)
    fit_max_points: int = Field(4000, ge=100)
    seed: int = 0

    connect_abs_m: float = Field(0.03, ge=0.0)
    connect_rel: float = Field(0.5, ge=0.0)
    terminate_abs_m: float = Field(0.05, ge=0.0)
    terminate_min_angle_deg: float = Field(30.0, ge=0.0, le=90.0)
    attach_max_gap_m: float = Field(0.15, ge=0.0)
    attach_max_angle_deg: float = Field(15.0, ge=0.0, le=90.0)
    ends_with_abs_m: float = Field(0.05, ge=0.0)
    adjacent_gap_m: float = Field(0.1, ge=0.0)
    extent_margin_m: float = Field(0.05, ge=0.0)

    continuity_gap_m: float = Field(0.6, ge=0.0)
    continuity_angle_deg: float = Field(35.0, ge=0.0, le=90.0)
    continuity_max_candidates: int = Field(3, ge=1)
    structural_gap_m: float = Field(0.3, ge=0.0)
    border_px: int = Field(4, ge=0)
    block_margin_m: float = Field(0.05, ge=0.0)

    focus_min_radius_m: float = Field(0.15, gt=0.0)
    small_object_m: float = Field(0.6, gt=0.0)
    occlusion_coverage_max: float = Field(0.6, ge=0.0, le=1.0)
    orbit_step_deg: float = Field(45.0, gt=0.0, le=180.0)
    pan_fraction: float = Field(0.5, gt=0.0, le=2.0)
    question_min_px: int = Field(48, ge=8)

    pipe_labels: Words = Field(default_factory=lambda: ["pipe", "duct", "conduit"])
    plane_labels: Words = Field(
        default_factory=lambda: ["wall", "floor", "ceiling", "partition", "plate", "door", "window", "vent", "light"]
    )
    surface_labels: Words = Field(default_factory=lambda: ["wall", "floor", "ceiling", "partition", "plate"])
    opening_labels: Words = Field(default_factory=lambda: ["door", "window"])
    terminal_labels: Words = Field(default_factory=lambda: ["sprinkler", "valve", "cap", "basin", "urinal"])

    @field_validator(
        "pipe_labels", "plane_labels", "surface_labels", "opening_labels", "terminal_labels", mode="before"
    )
    @classmethod
    def _split_words(cls, v: object) -> object:
        if isinstance(v, str):
            return [s.strip().lower() for s in v.split(",") if s.strip()]
        return v

    @model_validator(mode="after")
    def _check(self) -> "ReasonerSettings":
        if not self.pipe_labels:
            raise ValueError("ASBUILT_REASONER_PIPE_LABELS must name at least one label")
        return self
