"""SAM backend: segment-anything's automatic mask generator on a local checkpoint, predicted IoU as the score."""

from __future__ import annotations

import os

import numpy as np

from asbuilt.core.errors import BackendUnavailable, ConfigError

from ..protocol import Segmentation
from ..views import View

try:
    import torch
    from segment_anything import SamAutomaticMaskGenerator, sam_model_registry
except (ImportError, RuntimeError) as exc:  # torchvision built for another torch raises RuntimeError on import
    raise BackendUnavailable(
        f"segmenter backend 'sam' cannot import segment-anything and its torch/torchvision ({exc}); "
        "install the segmenter's 'sam' extra with a torchvision built for the installed torch"
    ) from exc

CHECKPOINT_SETTING = "ASBUILT_SEGMENTER_SAM_CHECKPOINT"
MODEL_TYPE_SETTING = "ASBUILT_SEGMENTER_SAM_MODEL_TYPE"


def load_sam(checkpoint: str, model_type: str, device: str = "cpu") -> "torch.nn.Module":
    """Build the `model_type` architecture from segment-anything's registry and load `checkpoint` (a state
    dict file) into it, strictly; every failure names the setting to fix."""
    if not checkpoint:
        raise BackendUnavailable(
            f"segmenter backend 'sam' needs {CHECKPOINT_SETTING}: the path of a local segment-anything "
            "checkpoint (weights are never downloaded)"
        )
    if not os.path.isfile(checkpoint):
        raise BackendUnavailable(f"{CHECKPOINT_SETTING}={checkpoint!r}: no such file")
    if model_type not in sam_model_registry:
        raise ConfigError(
            f"{MODEL_TYPE_SETTING}={model_type!r} is not a segment-anything model type; "
            f"choose one of {', '.join(sorted(sam_model_registry))}"
        )
    try:
        state = torch.load(checkpoint, map_location=device, weights_only=True)
    except Exception as exc:
        raise BackendUnavailable(f"{CHECKPOINT_SETTING}={checkpoint!r} is not a readable torch checkpoint ({exc})") from exc
    if not isinstance(state, dict):
        raise BackendUnavailable(f"{CHECKPOINT_SETTING}={checkpoint!r} holds a {type(state).__name__}, not a state dict")
    model = sam_model_registry[model_type](checkpoint=None)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ConfigError(
            f"{CHECKPOINT_SETTING}={checkpoint!r} does not fit {MODEL_TYPE_SETTING}={model_type!r}: "
            f"{str(exc).splitlines()[0]}"
        ) from exc
    return model.to(device).eval()


class SamSegmenter:
    """Class-agnostic masks from SamAutomaticMaskGenerator; masks may overlap, as SAM's do."""

    name = "sam"

    def __init__(
        self,
        *,
        checkpoint: str,
        model_type: str = "vit_h",
        device: str = "cpu",
        points_per_side: int = 32,
        pred_iou_thresh: float = 0.88,
        stability_score_thresh: float = 0.95,
        min_mask_region_area: int = 0,
    ) -> None:
        self.model = load_sam(checkpoint, model_type, device)
        self.generator = SamAutomaticMaskGenerator(
            self.model,
            points_per_side=points_per_side,
            pred_iou_thresh=pred_iou_thresh,
            stability_score_thresh=stability_score_thresh,
            min_mask_region_area=min_mask_region_area,
            output_mode="binary_mask",
        )

    def segment(self, view: View) -> Segmentation:
        """Masks (M, H, W) bool in decreasing predicted IoU, scores = predicted IoU clipped to 0..1.

        Depth and normals are not used by SAM; pixels with invalid depth are removed from every mask."""
        with torch.inference_mode():
            records = self.generator.generate(view.rgb)
        h, w = view.height, view.width
        records = sorted(records, key=lambda r: -float(r["predicted_iou"]))
        if not records:
            return Segmentation(np.zeros((0, h, w), bool), np.zeros(0, np.float32))
        masks = np.stack([np.asarray(r["segmentation"], dtype=bool) for r in records]) & view.valid[None]
        scores = np.clip(np.array([float(r["predicted_iou"]) for r in records], np.float32), 0.0, 1.0)
        keep = masks.reshape(masks.shape[0], -1).any(1)
        return Segmentation(masks[keep], scores[keep])
