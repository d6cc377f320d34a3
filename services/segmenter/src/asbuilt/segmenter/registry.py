"""Segmenter backend registry: name -> 'module:factory', importing only the chosen backend's module."""

from __future__ import annotations

from typing import TYPE_CHECKING

from asbuilt.core.errors import BackendUnavailable
from asbuilt.core.registry import Registry

from .protocol import Segmenter

if TYPE_CHECKING:
    from .settings import SegmenterSettings

BACKENDS: Registry[Segmenter] = Registry(
    "segmenter",
    {
        "classical": "asbuilt.segmenter.backends.classical:ClassicalSegmenter",
        "sam": "asbuilt.segmenter.backends.sam:SamSegmenter",
    },
)


def backend_kwargs(settings: "SegmenterSettings") -> dict[str, object]:
    """The constructor arguments of the backend `settings.backend` taken from settings."""
    if settings.backend == "classical":
        return {
            "depth_break": settings.depth_break,
            "crease_deg": settings.crease_deg,
            "colour_delta_e": settings.colour_delta_e,
            "min_area_frac": settings.min_area_frac,
            "max_masks": settings.max_masks,
            "patch_delta_e": settings.patch_delta_e,
            "min_run_ratio": settings.min_run_ratio,
            "groove_span_px": settings.groove_span_px,
            "neck_px": settings.neck_px,
            "patch_grow": settings.patch_grow,
            "island_solidity": settings.island_solidity,
            "shard_factor": settings.shard_factor,
        }
    if settings.backend == "sam":
        return {
            "checkpoint": settings.sam_checkpoint,
            "model_type": settings.sam_model_type,
            "device": settings.sam_device,
            "points_per_side": settings.sam_points_per_side,
            "pred_iou_thresh": settings.sam_pred_iou_thresh,
            "stability_score_thresh": settings.sam_stability_score_thresh,
            "min_mask_region_area": settings.sam_min_mask_region_area,
        }
    return {}


def create_backend(settings: "SegmenterSettings") -> Segmenter:
    """Build the configured backend; a missing library or checkpoint raises BackendUnavailable (no fallback)."""
    if settings.backend == "sam" and not settings.sam_checkpoint:
        raise BackendUnavailable(
            "segmenter backend 'sam' needs ASBUILT_SEGMENTER_SAM_CHECKPOINT: the path of a local "
            "segment-anything checkpoint (weights are never downloaded)"
        )
    return BACKENDS.create(settings.backend, **backend_kwargs(settings))
