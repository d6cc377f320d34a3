"""The backend contract every segmenter backend meets."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .views import View


@dataclass(frozen=True)
class Segmentation:
    """Masks (M, H, W) bool and scores (M,) float32 in 0..1 (the backend's confidence in each mask)."""

    masks: np.ndarray
    scores: np.ndarray


class Segmenter(Protocol):
    """Class-agnostic 2D segmentation of one view."""

    name: str

    def segment(self, view: View) -> Segmentation:
        """Masks and scores for `view`; raises asbuilt.core.errors.InputError for views it cannot take."""
        ...
