"""Wires the segmenter service: settings -> backend -> SEGMENT on the bus."""

from __future__ import annotations

import sys

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.service import run_service

from .registry import create_backend
from .service import SegmenterService
from .settings import SegmenterSettings


def setup(bus: Bus, settings: SegmenterSettings) -> SegmenterService:
    """Build the configured backend (start-up fails with a message naming what is missing) and serve SEGMENT."""
    service = SegmenterService(create_backend(settings), min_score=settings.min_score, max_masks=settings.max_masks)
    bus.serve(keys.SEGMENT, service.segment)
    return service


def main() -> int:
    """Run the segmenter process until SIGTERM/SIGINT."""
    return run_service("segmenter", SegmenterSettings, setup, backend=lambda s: s.backend, capabilities=["segment"])


if __name__ == "__main__":
    sys.exit(main())
