"""Segmentation quality against ground truth: mean best-match IoU of GT objects covering enough pixels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from asbuilt.core.errors import InputError

MIN_GT_PX = 400


def _iou_matrix(masks: np.ndarray, gt_instance: np.ndarray, min_gt_px: int) -> tuple[np.ndarray, np.ndarray]:
    """GT ids (G,) covering ≥ min_gt_px pixels and the IoU matrix (M, G) of masks (M, H, W) against them."""
    masks = np.asarray(masks, dtype=bool)
    gt = np.asarray(gt_instance)
    if masks.ndim != 3 or gt.ndim != 2 or masks.shape[1:] != gt.shape:
        raise InputError(f"masks must be (M, H, W) and gt (H, W) of the same size, got {masks.shape} and {gt.shape}")
    ids, counts = np.unique(gt[gt >= 0], return_counts=True)
    ids, counts = ids[counts >= min_gt_px], counts[counts >= min_gt_px]
    if ids.size == 0 or masks.shape[0] == 0:
        return ids, np.zeros((masks.shape[0], ids.size), np.float32)
    flat_gt = gt.reshape(-1)
    col = np.searchsorted(ids, flat_gt)
    hit = (flat_gt >= 0) & (col < ids.size) & (ids[np.minimum(col, ids.size - 1)] == flat_gt)
    onehot = np.zeros((flat_gt.size, ids.size), np.float32)
    onehot[np.flatnonzero(hit), col[hit]] = 1.0
    flat_masks = masks.reshape(masks.shape[0], -1).astype(np.float32)
    inter = flat_masks @ onehot
    union = flat_masks.sum(1)[:, None] + counts[None, :].astype(np.float32) - inter
    return ids, inter / np.maximum(union, 1.0)


def best_match_ious(masks: np.ndarray, gt_instance: np.ndarray, *, min_gt_px: int = MIN_GT_PX) -> dict[int, float]:
    """For each GT instance id covering ≥ min_gt_px pixels, the best IoU of any predicted mask.

    masks (M, H, W) bool (may overlap); gt_instance (H, W) int, negative = no object."""
    ids, iou = _iou_matrix(masks, gt_instance, min_gt_px)
    best = iou.max(0) if iou.shape[0] else np.zeros(ids.size)
    return {int(i): float(b) for i, b in zip(ids, best)}


def mask_best_ious(masks: np.ndarray, gt_instance: np.ndarray) -> np.ndarray:
    """(M,) float32: each predicted mask's best IoU with any GT instance (0 when there is none).

    Checks that scores mean something: well-matched masks should score higher than the rest."""
    ids, iou = _iou_matrix(masks, gt_instance, 1)
    return (iou.max(1) if ids.size else np.zeros(iou.shape[0])).astype(np.float32)


@dataclass
class QualityReport:
    """Best-match IoUs collected over views, grouped by category."""

    by_category: dict[str, list[float]] = field(default_factory=dict)

    def add(self, ious: dict[int, float], category_of: dict[int, str]) -> None:
        """Add one view's per-instance IoUs; `category_of` maps instance id → category name."""
        for inst, iou in ious.items():
            self.by_category.setdefault(category_of.get(inst, "unknown"), []).append(iou)

    def mean(self, category: str | None = None) -> float:
        """Mean best-match IoU of one category, or of every GT object when None (nan when empty)."""
        vals = self.by_category.get(category, []) if category else [v for vs in self.by_category.values() for v in vs]
        return float(np.mean(vals)) if vals else float("nan")

    def count(self, category: str | None = None) -> int:
        """Number of GT objects counted (in one category, or all)."""
        if category:
            return len(self.by_category.get(category, []))
        return sum(len(v) for v in self.by_category.values())

    def table(self) -> str:
        """Plain-text table: category, objects, mean best-match IoU; overall last."""
        lines = [f"{'category':<14}{'objects':>8}{'mean IoU':>10}"]
        for cat in sorted(self.by_category):
            lines.append(f"{cat:<14}{self.count(cat):>8}{self.mean(cat):>10.3f}")
        lines.append(f"{'overall':<14}{self.count():>8}{self.mean():>10.3f}")
        return "\n".join(lines)
