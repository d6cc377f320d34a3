"""Wires the fusion service onto the bus; its capability answers an explicit not-implemented error for now."""

from __future__ import annotations

import sys

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.service import not_implemented, run_service

from .settings import FusionSettings


def setup(bus: Bus, settings: FusionSettings) -> None:
    """Serve FUSE with a typed not_implemented error reply (never a fake result)."""
    bus.serve(keys.FUSE, not_implemented("RGB-D fusion"), inline=True)


def main() -> int:
    """Run the fusion process until SIGTERM/SIGINT."""
    return run_service("fusion", FusionSettings, setup, capabilities=[])


if __name__ == "__main__":
    sys.exit(main())
