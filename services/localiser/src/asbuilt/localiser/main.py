"""Wires the localiser service onto the bus; its capability answers an explicit not-implemented error for now."""

from __future__ import annotations

import sys

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.service import not_implemented, run_service

from .settings import LocaliserSettings


def setup(bus: Bus, settings: LocaliserSettings) -> None:
    """Serve LOCALISE with a typed not_implemented error reply (never a fake result)."""
    bus.serve(keys.LOCALISE, not_implemented("floorplan localisation"), inline=True)


def main() -> int:
    """Run the localiser process until SIGTERM/SIGINT."""
    return run_service("localiser", LocaliserSettings, setup, capabilities=[])


if __name__ == "__main__":
    sys.exit(main())
