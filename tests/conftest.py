"""Fixtures for cross-service tests."""

from asbuilt.core.testing import zenoh_router  # noqa: F401
