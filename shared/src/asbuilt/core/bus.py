"""Thin typed bus over zenoh: publish/subscribe, serve/request with deadlines and typed errors, liveliness."""

from __future__ import annotations

import json
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Generic, TypeVar

import zenoh
from pydantic import BaseModel

from . import codec
from .errors import (
    ERRORS_BY_CODE,
    AsbuiltError,
    BusError,
    BusUnavailable,
    DeadlineExceeded,
    NoResponder,
    RemoteError,
)
from .logging import get_logger
from .messages.common import ErrorReply
from .settings import BusSettings

log = get_logger(__name__)

Req = TypeVar("Req", bound=BaseModel)
Resp = TypeVar("Resp", bound=BaseModel)

LIVE_PREFIX = "asbuilt/live"


@dataclass(frozen=True)
class Endpoint(Generic[Req, Resp]):
    """A request/reply key with the models it carries; `key` may hold `{placeholders}`."""

    key: str
    request: type[Req]
    response: type[Resp]

    def at(self, **parts: str) -> "Endpoint[Req, Resp]":
        """The same endpoint with its placeholders filled in."""
        return Endpoint(self.key.format(**parts), self.request, self.response)


@dataclass(frozen=True)
class Topic(Generic[Req]):
    """A publish/subscribe key with the model it carries."""

    key: str
    model: type[Req]

    def at(self, **parts: str) -> "Topic[Req]":
        """The same topic with its placeholders filled in."""
        return Topic(self.key.format(**parts), self.model)


def zenoh_config(settings: BusSettings, *, mode: str | None = None, listen: list[str] | None = None) -> zenoh.Config:
    """A zenoh config with multicast scouting off and explicit endpoints."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode or settings.zenoh_mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if listen is not None:
        cfg.insert_json5("listen/endpoints", json.dumps(listen))
    if (mode or settings.zenoh_mode) != "router":
        cfg.insert_json5("connect/endpoints", json.dumps(settings.zenoh_connect))
        cfg.insert_json5("connect/timeout_ms", str(int(settings.connect_timeout_s * 1000)))
        cfg.insert_json5("connect/exit_on_failure", "true")
    return cfg


def _error_from_reply(payload: bytes, key: str) -> AsbuiltError:
    try:
        err = codec.decode_model(payload, ErrorReply)
    except AsbuiltError:
        text = bytes(payload).decode("utf-8", "replace")
        if "timeout" in text.lower():
            return DeadlineExceeded(f"no answer on {key} before the deadline")
        return BusError(f"error reply on {key}: {text}")
    cls = ERRORS_BY_CODE.get(err.code)
    if cls is not None and cls not in (AsbuiltError,) and cls.__init__ is AsbuiltError.__init__:
        exc = cls(err.message, detail=err.detail)
    else:
        exc = RemoteError(err.code, err.message, service=err.service, detail=err.detail)
    exc.service = err.service  # type: ignore[attr-defined]
    return exc


class Bus:
    """One zenoh session for one process instance; every service and client talks through this."""

    def __init__(self, service: str, settings: BusSettings | None = None, *, instance: str = "", workers: int = 8) -> None:
        self.service = service
        self.settings = settings or BusSettings()
        self.instance = instance or f"{service}-{uuid.uuid4().hex[:8]}"
        try:
            self.session = zenoh.open(zenoh_config(self.settings))
        except zenoh.ZError as exc:
            raise BusUnavailable(
                f"{service}: cannot reach the zenoh router at {', '.join(self.settings.zenoh_connect)} "
                f"within {self.settings.connect_timeout_s:g} s; start it (`asbuilt up` does) or set "
                f"ASBUILT_ZENOH_CONNECT to its endpoint ({exc})"
            ) from exc
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"{service}-handler")
        self._declared: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._closed = threading.Event()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def declare_liveliness(self) -> str:
        """Declare this instance's liveliness token `asbuilt/live/<service>/<instance>`; returns its key."""
        key = f"{LIVE_PREFIX}/{self.service}/{self.instance}"
        self._declared.append(self.session.liveliness().declare_token(key))
        return key

    def watch_liveliness(self, on_change: Callable[[str, str, bool], None], service: str = "*") -> None:
        """Call on_change(service, instance, alive) for every token now present and every later change."""

        def _cb(sample: zenoh.Sample) -> None:
            parts = str(sample.key_expr).split("/")
            if len(parts) >= 4:
                on_change(parts[2], parts[3], sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(f"{LIVE_PREFIX}/{service}/*", _cb, history=True)
        self._declared.append(sub)

    def alive(self, service: str = "*", timeout_s: float = 2.0) -> dict[str, list[str]]:
        """Instances with a liveliness token now, by service."""
        out: dict[str, list[str]] = {}
        for reply in self.session.liveliness().get(f"{LIVE_PREFIX}/{service}/*", timeout=timeout_s):
            if reply.ok is not None:
                parts = str(reply.ok.key_expr).split("/")
                out.setdefault(parts[2], []).append(parts[3])
        return {k: sorted(v) for k, v in out.items()}

    def publish(self, topic: Topic[Req] | str, msg: BaseModel | Any) -> None:
        """Put one message on a topic."""
        key = topic.key if isinstance(topic, Topic) else topic
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key)
            self._declared.append(pub)
        pub.put(codec.encode(msg))

    def subscribe(self, topic: Topic[Req], callback: Callable[[Req], None]) -> Any:
        """Call `callback` with each decoded message on the topic (zenoh's thread: keep it short)."""

        def _cb(sample: zenoh.Sample) -> None:
            try:
                callback(codec.decode_model(sample.payload.to_bytes(), topic.model))
            except Exception:
                log.exception("subscriber on %s failed", topic.key)

        sub = self.session.declare_subscriber(topic.key, _cb)
        self._declared.append(sub)
        return sub

    def serve(self, endpoint: Endpoint[Req, Resp], handler: Callable[[Req], Resp], *, inline: bool = False) -> Any:
        """Answer requests on `endpoint.key` with `handler`; AsbuiltError becomes a typed error reply.

        Handlers run on the bus's thread pool unless `inline` (for answers that take microseconds)."""

        def _answer(query: zenoh.Query) -> None:
            try:
                payload = query.payload
                req = codec.decode_model(payload.to_bytes() if payload is not None else codec.encode({}), endpoint.request)
                resp = handler(req)
                if not isinstance(resp, endpoint.response):
                    raise TypeError(f"handler for {endpoint.key} returned {type(resp).__name__}, not {endpoint.response.__name__}")
                query.reply(query.key_expr, codec.encode_model(resp))
            except AsbuiltError as exc:
                query.reply_err(codec.encode_model(ErrorReply(code=exc.code, message=exc.message, service=self.instance, detail=_plain(exc.detail))))
            except Exception as exc:
                log.exception("handler for %s failed", endpoint.key)
                query.reply_err(codec.encode_model(ErrorReply(code="internal", message=f"{type(exc).__name__}: {exc}", service=self.instance)))
            finally:
                query.drop()

        def _cb(query: zenoh.Query) -> None:
            if inline:
                _answer(query)
            else:
                self._pool.submit(_answer, query)

        q = self.session.declare_queryable(endpoint.key, _cb, complete=True)
        self._declared.append(q)
        return q

    def request(self, endpoint: Endpoint[Req, Resp], msg: Req, *, timeout_s: float | None = None) -> Resp:
        """Send one request and return the first answer; raises the replied error, NoResponder or DeadlineExceeded."""
        timeout = timeout_s if timeout_s is not None else self.settings.request_timeout_s
        start = time.monotonic()
        replies = self.session.get(
            endpoint.key,
            payload=codec.encode_model(msg),
            timeout=timeout,
            target=zenoh.QueryTarget.BEST_MATCHING,
        )
        for reply in replies:
            if reply.ok is not None:
                return codec.decode_model(reply.ok.payload.to_bytes(), endpoint.response)
            raise _error_from_reply(reply.err.payload.to_bytes(), endpoint.key)
        elapsed = time.monotonic() - start
        if elapsed >= timeout * 0.95:
            raise DeadlineExceeded(f"no answer on {endpoint.key} within {timeout:g} s")
        raise NoResponder(f"nobody serves {endpoint.key}; is that service running?")

    def request_all(self, endpoint: Endpoint[Req, Resp], msg: Req, *, timeout_s: float = 2.0) -> list[Resp | AsbuiltError]:
        """Send one request to every matching queryable and collect all answers and errors."""
        out: list[Resp | AsbuiltError] = []
        for reply in self.session.get(endpoint.key, payload=codec.encode_model(msg), timeout=timeout_s, target=zenoh.QueryTarget.ALL):
            if reply.ok is not None:
                out.append(codec.decode_model(reply.ok.payload.to_bytes(), endpoint.response))
            else:
                out.append(_error_from_reply(reply.err.payload.to_bytes(), endpoint.key))
        return out

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._pool.shutdown(wait=False, cancel_futures=True)
        for item in reversed(self._declared):
            try:
                item.undeclare()
            except Exception:
                pass
        try:
            self.session.close()
        except Exception:
            pass


def _plain(detail: dict) -> dict:
    return json.loads(json.dumps(detail, default=str))
