"""Wiring of the vlm_broker service: liveliness of vlm_worker -> Broker; VLM_SUBMIT answered without blocking the bus pool."""

from __future__ import annotations

import json

import zenoh

from asbuilt.core import codec, keys
from asbuilt.core.bus import Bus
from asbuilt.core.errors import AsbuiltError
from asbuilt.core.logging import get_logger
from asbuilt.core.messages.common import ErrorReply
from asbuilt.core.messages.vlm import VlmRequest, VlmResponse
from asbuilt.core.service import run_service

from .broker import Broker
from .settings import VlmBrokerSettings

log = get_logger(__name__)


class BrokerService:
    """The broker with its bus wiring; `close()` undeclares the submit queryable and stops the broker."""

    def __init__(self, bus: Bus, settings: VlmBrokerSettings) -> None:
        self.bus = bus

        def send(worker: str, req: VlmRequest, timeout_s: float) -> VlmResponse:
            return bus.request(keys.VLM_WORKER_TASK.at(instance=worker), req, timeout_s=timeout_s)

        self.broker = Broker(settings, send, instance=bus.instance)
        self.metrics_port = self.broker.metrics.serve_http(settings.metrics_port, settings.metrics_host) if settings.metrics_port else 0
        bus.watch_liveliness(self._on_liveliness, service="vlm_worker")
        self._queryable = bus.session.declare_queryable(keys.VLM_SUBMIT.key, self._on_query, complete=True)
        bus.serve(keys.VLM_BROKER_STATS, lambda _req: self.broker.stats(), inline=True)

    def _on_liveliness(self, service: str, instance: str, alive: bool) -> None:
        if alive:
            self.broker.worker_up(instance)
        else:
            self.broker.worker_down(instance)

    def _on_query(self, query: zenoh.Query) -> None:
        """Decode on zenoh's thread and hand over; the reply goes out from whichever thread ends the task."""
        try:
            payload = query.payload
            req = codec.decode_model(payload.to_bytes() if payload is not None else b"", VlmRequest)
        except AsbuiltError as exc:
            self._reply(query, exc)
            return
        self.broker.submit(req, lambda outcome: self._reply(query, outcome))

    def _reply(self, query: zenoh.Query, outcome: VlmResponse | AsbuiltError) -> None:
        try:
            if isinstance(outcome, VlmResponse):
                query.reply(query.key_expr, codec.encode_model(outcome))
            else:
                err = ErrorReply(code=outcome.code, message=outcome.message, service=self.bus.instance, detail=json.loads(json.dumps(outcome.detail, default=str)))
                query.reply_err(codec.encode_model(err))
        except Exception as exc:
            log.warning("could not reply to a submission (caller gone?): %s", exc)
        finally:
            query.drop()

    def close(self) -> None:
        """Stop taking submissions, then stop the broker."""
        try:
            self._queryable.undeclare()
        except Exception:
            pass
        self.broker.close()


def setup(bus: Bus, settings: VlmBrokerSettings) -> BrokerService:
    """Start the broker on this bus."""
    return BrokerService(bus, settings)


def main() -> int:
    """Run the broker until stopped."""
    return run_service("vlm_broker", VlmBrokerSettings, setup, capabilities=["submit", "stats"])
