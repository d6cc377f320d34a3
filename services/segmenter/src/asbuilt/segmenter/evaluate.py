"""Segmentation quality against ground truth: mean best-match IoU of GT objects covering enough pixels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from asbuilt.core.errors import InputError

MIN_GT_PX = 400


def best_match_ious(masks: np.ndarray, gt_instance: np.ndarray, *, min_gt_px: int = MIN_GT_PX) -> dict[int, float]:
    """For each GT instance id covering ≥ min_gt_px pixels, the best IoU of any predicted mask.

    masks (M, H, W) bool (may overlap); gt_instance (H, W) int, negative = no object."""
    masks = np.asarray(masks, dtype=bool)
    gt = np.asarray(gt_instance)
    if masks.ndim != 3 or gt.ndim != 2 or masks.shape[1:] != gt.shape:
        raise InputError(f"masks must be (M, H, W) and gt (H, W) of the same size, got {masks.shape} and {gt.shape}")
    ids, counts = np.unique(gt[gt >= 0], return_counts=True)
    ids = ids[counts >= min_gt_px]
    counts = counts[counts >= min_gt_px]
    if ids.size == 0:
        return {}
    if masks.shape[0] == 0:
        return {int(i): 0.0 for i in ids}
    flat_gt = gt.reshape(-1)
    onehot = np.zeros((flat_gt.size, ids.size), np.float32)
    col = np.searchsorted(ids, flat_gt)
    hit = (flat_gt >= 0) & (col < ids.size) & (ids[np.minimum(col, ids.size - 1)] == flat_gt)
    onehot[np.flatnonzero(hit), col[hit]] = 1.0
    flat_masks = masks.reshape(masks.shape[0], -1).astype(np.float32)
    inter = flat_masks @ onehot  # (M, G)
    union = flat_masks.sum(1)[:, None] + counts[None, :].astype(np.float32) - inter
    iou = inter / np.maximum(union, 1.0)
    best = iou.max(0)
    return {int(i): float(b) for i, b in zip(ids, best)}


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
