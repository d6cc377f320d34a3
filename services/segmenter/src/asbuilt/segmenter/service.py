"""Segmenter service logic: validate a SegmentRequest, run the backend, return a MaskSet (no bus code here)."""

from __future__ import annotations

import threading

import numpy as np

from asbuilt.core.errors import ModelOutputError
from asbuilt.core.messages.masks import MaskSet, SegmentRequest

from .protocol import Segmenter
from .views import view_from_request


class SegmenterService:
    """Answers segment requests with one backend; one view at a time per backend (models are not re-entrant)."""

    def __init__(self, backend: Segmenter, *, min_score: float = 0.0, max_masks: int = 200) -> None:
        self.backend = backend
        self.min_score = float(min_score)
        self.max_masks = int(max_masks)
        self._lock = threading.Lock()

    def segment(self, req: SegmentRequest) -> MaskSet:
        """Masks of the requested view, each pixel in at most one mask for the classical backend.

        Raises InputError for malformed views and ModelOutputError when a backend returns malformed masks."""
        view = view_from_request(req)
        with self._lock:
            result = self.backend.segment(view)
        masks = np.asarray(result.masks)
        scores = np.asarray(result.scores, dtype=np.float32).reshape(-1)
        if masks.dtype != bool or masks.ndim != 3 or masks.shape[1:] != (view.height, view.width):
            raise ModelOutputError(
                f"{self.backend.name} returned masks of shape {masks.shape} ({masks.dtype}) for a "
                f"{view.width}x{view.height} view"
            )
        if scores.shape[0] != masks.shape[0] or (scores.size and not np.isfinite(scores).all()):
            raise ModelOutputError(f"{self.backend.name} returned {scores.shape[0]} scores for {masks.shape[0]} masks")
        scores = np.clip(scores, 0.0, 1.0)
        keep = np.flatnonzero(scores >= self.min_score)[: self.max_masks]
        return MaskSet.from_dense(masks[keep], scores[keep], backend=self.backend.name)

    def close(self) -> None:
        """Release the backend's resources, where it holds any."""
        closer = getattr(self.backend, "close", None)
        if callable(closer):
            closer()
