"""Lazy backend registry: a name maps to 'module:attr', and only the chosen module is imported."""

from __future__ import annotations

import importlib
from typing import Generic, TypeVar

from .errors import BackendUnavailable, ConfigError

T = TypeVar("T")


class Registry(Generic[T]):
    """Name → factory path; `create(name, **kw)` imports the one module it needs."""

    def __init__(self, kind: str, entries: dict[str, str]) -> None:
        self.kind = kind
        self._entries = dict(entries)

    def names(self) -> list[str]:
        """Registered backend names, the embedded default first."""
        return list(self._entries)

    def register(self, name: str, target: str) -> None:
        """Add or replace a backend as 'package.module:factory'."""
        self._entries[name] = target

    def load(self, name: str):
        """Import and return the factory registered under `name`."""
        if name not in self._entries:
            raise ConfigError(f"unknown {self.kind} backend {name!r}; choose one of {', '.join(self._entries)}")
        module_name, _, attr = self._entries[name].partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise BackendUnavailable(
                f"{self.kind} backend {name!r} needs a library that is not installed ({exc.name or exc}); "
                f"install the service's '{name}' extra"
            ) from exc
        return getattr(module, attr)

    def create(self, name: str, **kwargs: object) -> T:
        """Build the backend `name` with keyword settings."""
        return self.load(name)(**kwargs)
