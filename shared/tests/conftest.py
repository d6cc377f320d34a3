"""Fixtures for tests that need a real zenoh router on loopback."""

from asbuilt.core.testing import zenoh_router  # noqa: F401
