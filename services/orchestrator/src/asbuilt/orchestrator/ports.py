"""What the segment loop needs from the other services, as a Protocol, and its implementation over the bus."""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from asbuilt.core import keys
from asbuilt.core.bus import Endpoint
from asbuilt.core.errors import ModelOutputError, NoResponder
from asbuilt.core.messages import (
    AlignRequest,
    AlignResult,
    AnchorPair,
    Camera,
    LabelMasksAnswer,
    LabelMasksTask,
    MaskSet,
    RenderRequest,
    RenderResult,
    SceneRef,
    SegmentRequest,
    VerifyAnswer,
    VerifyTask,
    VlmRequest,
)
from asbuilt.core.messages.reasoner import ReasonRequest, ReasonResult


class Ports(Protocol):
    """The calls one segment job makes to other services."""

    def align(self, scene: SceneRef, anchors: list[AnchorPair]) -> AlignResult: ...

    def render(self, scene: SceneRef, camera: Camera, attributes: np.ndarray | None = None,
               attribute_names: list[str] | None = None) -> RenderResult: ...

    def segment(self, rgb: np.ndarray, depth_m: np.ndarray, camera: Camera,
                normals: np.ndarray | None = None) -> MaskSet: ...

    def label(self, task: LabelMasksTask, deadline_s: float) -> LabelMasksAnswer: ...

    def verify(self, task: VerifyTask, deadline_s: float) -> VerifyAnswer: ...

    def reason(self, request: ReasonRequest) -> ReasonResult: ...


def reason_endpoint() -> Endpoint:
    """The reasoner's endpoint from the key table."""
    return keys.REASON


class BusPorts:
    """`Ports` over a `Bus`: one request per call, with deadlines from the loop settings. A call that finds nobody
    serving its key (a service or the router restarting) is tried again with back-off for up to
    reconnect_s seconds before the error reaches the job."""

    def __init__(self, bus, *, render_timeout_s: float = 120.0, segment_timeout_s: float = 120.0,
                 align_timeout_s: float = 300.0, reason_timeout_s: float = 60.0, reconnect_s: float = 30.0) -> None:
        self.bus = bus
        self.render_timeout_s = render_timeout_s
        self.segment_timeout_s = segment_timeout_s
        self.align_timeout_s = align_timeout_s
        self.reason_timeout_s = reason_timeout_s
        self.reconnect_s = reconnect_s

    def _request(self, key, msg, *, timeout_s: float):
        """bus.request, tried again on NoResponder (0.5 s doubling to 4 s) until reconnect_s have passed."""
        give_up = time.monotonic() + self.reconnect_s
        pause = 0.5
        while True:
            try:
                return self.bus.request(key, msg, timeout_s=timeout_s)
            except NoResponder:
                if time.monotonic() + pause > give_up:
                    raise
                time.sleep(pause)
                pause = min(4.0, 2 * pause)

    def align(self, scene: SceneRef, anchors: list[AnchorPair]) -> AlignResult:
        return self._request(keys.ALIGN, AlignRequest(scene=scene, anchors=anchors), timeout_s=self.align_timeout_s)

    def render(self, scene: SceneRef, camera: Camera, attributes: np.ndarray | None = None,
               attribute_names: list[str] | None = None) -> RenderResult:
        req = RenderRequest(scene=scene, camera=camera, want_ids=False, attributes=attributes,
                            attribute_names=list(attribute_names or []))
        return self._request(keys.RENDER, req, timeout_s=self.render_timeout_s)

    def segment(self, rgb: np.ndarray, depth_m: np.ndarray, camera: Camera,
                normals: np.ndarray | None = None) -> MaskSet:
        req = SegmentRequest(rgb=rgb, depth_m=depth_m, camera=camera, normals=normals, granularity="parts")
        return self._request(keys.SEGMENT, req, timeout_s=self.segment_timeout_s)

    def label(self, task: LabelMasksTask, deadline_s: float) -> LabelMasksAnswer:
        resp = self._request(keys.VLM_SUBMIT, VlmRequest(task=task, deadline_s=deadline_s), timeout_s=deadline_s + 5)
        if not isinstance(resp.answer, LabelMasksAnswer):
            raise ModelOutputError(f"VLM answered {resp.answer.kind} to a label_masks task")
        return resp.answer

    def verify(self, task: VerifyTask, deadline_s: float) -> VerifyAnswer:
        resp = self._request(keys.VLM_SUBMIT, VlmRequest(task=task, deadline_s=deadline_s), timeout_s=deadline_s + 5)
        if not isinstance(resp.answer, VerifyAnswer):
            raise ModelOutputError(f"VLM answered {resp.answer.kind} to a verify task")
        return resp.answer

    def reason(self, request: ReasonRequest) -> ReasonResult:
        return self._request(reason_endpoint(), request, timeout_s=self.reason_timeout_s)
