"""The one table of zenoh key expressions and the models each carries."""

from __future__ import annotations

from .bus import LIVE_PREFIX, Endpoint, Topic
from .messages import (
    AlignRequest,
    AlignResult,
    Health,
    JobEvent,
    MaskSet,
    RenderRequest,
    RenderResult,
    SegmentRequest,
    VlmRequest,
    VlmResponse,
)
from .messages.common import Ack, CapabilityRequest
from .messages.jobs import Empty, JobControl, JobEventList, JobEventsQuery, JobList, JobState, JobSubmit
from .messages.reasoner import ReasonRequest, ReasonResult
from .messages.vlm import VlmBrokerStats

SERVICES = (
    "gateway",
    "orchestrator",
    "renderer",
    "segmenter",
    "vlm_broker",
    "vlm_worker",
    "reasoner",
    "localiser",
    "fusion",
)

LIVELINESS = LIVE_PREFIX + "/{service}/{instance}"

HEALTH = Endpoint("asbuilt/{service}/health", Empty, Health)
"""Any instance of a service; `.at(service=...)`."""
INSTANCE_HEALTH = Endpoint("asbuilt/{service}/instance/{instance}/health", Empty, Health)

RENDER = Endpoint("asbuilt/renderer/render", RenderRequest, RenderResult)
ALIGN = Endpoint("asbuilt/renderer/align", AlignRequest, AlignResult)

SEGMENT = Endpoint("asbuilt/segmenter/segment", SegmentRequest, MaskSet)

VLM_SUBMIT = Endpoint("asbuilt/vlm_broker/submit", VlmRequest, VlmResponse)
"""Callers submit tasks to the broker here."""
VLM_WORKER_TASK = Endpoint("asbuilt/vlm_worker/instance/{instance}/task", VlmRequest, VlmResponse)
"""The broker dispatches to one worker instance here (zenoh does not load-balance queryables)."""

JOB_SUBMIT = Endpoint("asbuilt/orchestrator/jobs/submit", JobSubmit, JobState)
JOB_CONTROL = Endpoint("asbuilt/orchestrator/jobs/control", JobControl, JobState)
JOB_LIST = Endpoint("asbuilt/orchestrator/jobs/list", Empty, JobList)
JOB_EVENT_LOG = Endpoint("asbuilt/orchestrator/jobs/events", JobEventsQuery, JobEventList)
"""Events of a job logged by the orchestrator that holds it: a gateway back-fills what it missed while down."""
JOB_EVENTS = Topic("asbuilt/jobs/{job_id}/events", JobEvent)
"""Progress and trace events of one job; subscribe to `asbuilt/jobs/*/events` for all."""
ALL_JOB_EVENTS = Topic("asbuilt/jobs/*/events", JobEvent)

LOCALISE = Endpoint("asbuilt/localiser/localise", CapabilityRequest, Ack)
"""Floorplan localisation of a photo (not implemented yet: answers a not_implemented error)."""
FUSE = Endpoint("asbuilt/fusion/fuse", CapabilityRequest, Ack)
"""RGB-D fusion into an instance-labelled reconstruction (not implemented yet: answers a not_implemented error)."""


REASON = Endpoint("asbuilt/reasoner/reason", ReasonRequest, ReasonResult)
"""Scene graph, plausibility chain, verify questions, hypotheses and operations for the current instances."""


VLM_BROKER_STATS = Endpoint("asbuilt/vlm_broker/stats", Empty, VlmBrokerStats)
"""Queue length, live workers with their tasks in flight, and counters of the broker (any instance)."""
