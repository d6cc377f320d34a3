"""Fixtures for the vlm_broker tests: a real zenoh router on loopback."""

from asbuilt.core.testing import zenoh_router  # noqa: F401
