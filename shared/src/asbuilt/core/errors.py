"""The one exception tree of asbuilt; every error a service can reply with maps to a code here."""

from __future__ import annotations


class AsbuiltError(Exception):
    """Base of every error asbuilt raises on purpose."""

    code = "internal"
    http_status = 500

    def __init__(self, message: str, *, detail: dict | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.detail = detail or {}


class ConfigError(AsbuiltError):
    """A setting is missing or invalid."""

    code = "config"
    http_status = 500


class InputError(AsbuiltError):
    """Input from a user or another service is malformed or out of range."""

    code = "invalid_input"
    http_status = 422


class DataError(InputError):
    """A data file (splat, cloud, anchors) is unreadable or inconsistent; names the file and problem."""

    code = "invalid_data"

    def __init__(self, path: object, problem: str, *, detail: dict | None = None) -> None:
        super().__init__(f"{path}: {problem}", detail={"path": str(path), "problem": problem, **(detail or {})})
        self.path = str(path)
        self.problem = problem


class AlignmentError(InputError):
    """The splat and the cloud could not be registered (no convergence, degenerate anchors)."""

    code = "alignment_failed"


class NotFound(AsbuiltError):
    """The named thing does not exist (or is not visible to the caller)."""

    code = "not_found"
    http_status = 404


class NotImplementedCapability(AsbuiltError):
    """The capability exists in the contract but is not built yet; never answered with a fake result."""

    code = "not_implemented"
    http_status = 501


class BusError(AsbuiltError):
    """The message bus failed: no router, no answer, or a broken reply."""

    code = "bus"
    http_status = 503


class BusUnavailable(BusError):
    """No zenoh endpoint could be reached at start-up."""

    code = "bus_unavailable"


class NoResponder(BusError):
    """Nobody serves the requested key."""

    code = "no_responder"


class DeadlineExceeded(BusError):
    """A request got no answer before its deadline."""

    code = "deadline_exceeded"
    http_status = 504


class Busy(AsbuiltError):
    """A bounded queue is full; try again later."""

    code = "busy"
    http_status = 429


class ModelOutputError(AsbuiltError):
    """A model returned output that does not fit the task's schema."""

    code = "model_output"
    http_status = 502


class BackendUnavailable(AsbuiltError):
    """A backend's library, weights or endpoint is missing; names what to install or set."""

    code = "backend_unavailable"
    http_status = 503


class Cancelled(AsbuiltError):
    """The work was cancelled by its owner."""

    code = "cancelled"
    http_status = 409


class RemoteError(AsbuiltError):
    """An error reply from another service, carrying that service's code."""

    def __init__(self, code: str, message: str, *, service: str = "", detail: dict | None = None) -> None:
        super().__init__(message, detail=detail)
        self.code = code
        self.service = service


ERRORS_BY_CODE: dict[str, type[AsbuiltError]] = {
    cls.code: cls
    for cls in (
        AsbuiltError,
        ConfigError,
        InputError,
        DataError,
        AlignmentError,
        NotFound,
        NotImplementedCapability,
        BusError,
        BusUnavailable,
        NoResponder,
        DeadlineExceeded,
        Busy,
        ModelOutputError,
        BackendUnavailable,
        Cancelled,
    )
}
