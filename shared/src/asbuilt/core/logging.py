"""JSON-lines logging to stderr with service and instance fields; `log_context` adds fields such as job_id."""

from __future__ import annotations

import contextvars
import json
import logging
import sys
import time

_context: contextvars.ContextVar[dict] = contextvars.ContextVar("asbuilt_log_context", default={})
_static: dict[str, str] = {}


class JsonFormatter(logging.Formatter):
    """Formats a record as one JSON object a line."""

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
            **_static,
            **_context.get(),
        }
        extra = getattr(record, "fields", None)
        if isinstance(extra, dict):
            out.update(extra)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def setup_logging(service: str, instance: str = "", level: str = "INFO") -> None:
    """Route every logger to JSON lines on stderr, tagged with the service and instance."""
    _static.update({"service": service, "instance": instance})
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


class log_context:
    """Context manager that adds fields (e.g. job_id) to every log line inside it."""

    def __init__(self, **fields: object) -> None:
        self.fields = fields
        self._token: contextvars.Token | None = None

    def __enter__(self) -> "log_context":
        self._token = _context.set({**_context.get(), **self.fields})
        return self

    def __exit__(self, *exc: object) -> None:
        if self._token is not None:
            _context.reset(self._token)


def get_logger(name: str) -> logging.Logger:
    """The logger for a module."""
    return logging.getLogger(name)
