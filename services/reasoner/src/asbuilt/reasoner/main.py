"""Wires the reasoner onto the bus: settings → Reasoner → REASON endpoint."""

from __future__ import annotations

import sys

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.service import run_service

from .service import Reasoner
from .settings import ReasonerSettings


def setup(bus: Bus, settings: ReasonerSettings) -> Reasoner:
    """Serve REASON with a Reasoner built from the settings."""
    reasoner = Reasoner(settings)
    bus.serve(keys.REASON, reasoner.reason)
    return reasoner


def main() -> int:
    """Run the reasoner process until SIGTERM/SIGINT."""
    return run_service("reasoner", ReasonerSettings, setup, capabilities=["reason"])


if __name__ == "__main__":
    sys.exit(main())
