"""Settings of the segmenter service (env prefix ASBUILT_SEGMENTER_)."""

from __future__ import annotations

from pydantic import Field, field_validator
from pydantic_settings import SettingsConfigDict

from asbuilt.core.settings import ServiceSettings

from .registry import BACKENDS


class SegmenterSettings(ServiceSettings):
    """Backend choice and its thresholds; SAM needs a local checkpoint (weights are never downloaded)."""

    model_config = SettingsConfigDict(env_prefix="ASBUILT_SEGMENTER_", extra="ignore")

    backend: str = "classical"
    max_masks: int = Field(200, ge=1, le=10000)
    min_score: float = Field(0.0, ge=0.0, le=1.0)
    """Masks scoring below this are not returned (0 keeps all; the agent's own ambiguity threshold is 0.7)."""

    depth_break: float = Field(0.04, gt=0.0, lt=1.0)
    """classical: relative depth jump that separates two surfaces."""
    crease_deg: float = Field(25.0, gt=0.0, lt=90.0)
    """classical: concave normal change (degrees) that separates two surfaces, e.g. wall and ceiling."""
    colour_delta_e: float = Field(9.0, gt=0.0)
    """classical: CIELAB colour difference of an edge between objects."""
    min_area_frac: float = Field(0.0005, ge=0.0, lt=0.5)
    """classical: smallest mask as a share of the image."""
    patch_delta_e: float = Field(5.0, ge=0.0)
    """classical: CIELAB departure from a large region's smooth colour that carves out a compact patch
    (flush ceiling lights, grilles); 0 turns it off."""
    min_run_ratio: float = Field(4.0, ge=0.0)
    """classical: elongation (major / minor axis) above which touching look-alike fragments join into one
    thin run such as a pipe; 0 turns it off."""

    groove_span_px: int = Field(6, ge=0, le=32)
    """classical: a pixel whose normal turns away from the normals this far off on both sides (the joint
    between two coplanar panels) cuts like a crease; 0 turns it off."""
    neck_px: int = Field(2, ge=0, le=16)
    """classical: a seed region that erosion by this many pixels parts into large cores is split at the
    neck (a joint whose edge fades for a pixel or two); 0 turns it off."""
    patch_grow: bool = True
    """classical: carved patches grow up to the outline around them (a luminaire's frame)."""
    island_solidity: float = Field(0.6, ge=0.0, le=1.0)
    """classical: fragments forming a solid island inside one large region (a window's panes, mullions
    and sill) join when they cover this share of their convex hull; 0 turns it off."""
    shard_factor: float = Field(10.0, ge=0.0)
    """classical: regions under this many times the smallest mask that touch two or more such regions (a
    textured frame broken into pieces) go to their most similar neighbours; 0 turns it off."""

    sam_checkpoint: str = ""
    """sam: path of a segment-anything checkpoint (.pth state dict)."""
    sam_model_type: str = "vit_h"
    """sam: vit_h, vit_l or vit_b (must match the checkpoint)."""
    sam_device: str = "cpu"
    sam_points_per_side: int = Field(32, ge=1, le=128)
    sam_pred_iou_thresh: float = Field(0.88, ge=0.0, le=1.0)
    sam_stability_score_thresh: float = Field(0.95, ge=0.0, le=1.0)
    sam_min_mask_region_area: int = Field(0, ge=0)

    @field_validator("backend")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in BACKENDS.names():
            raise ValueError(f"ASBUILT_SEGMENTER_BACKEND must be one of {', '.join(BACKENDS.names())}, got {v!r}")
        return v
