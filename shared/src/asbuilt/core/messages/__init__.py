"""Frozen pydantic message models exchanged on the bus; import them from here."""

from .base import Message, NDArray
from .camera import Camera
from .common import ErrorReply, Health, JobEvent, Ack
from .render import AnchorPair, RenderRequest, RenderResult, AlignRequest, AlignResult, SceneRef
from .masks import MaskSet, SegmentRequest
from .vlm import (
    VlmRequest,
    VlmResponse,
    VlmTask,
    VlmAnswer,
    LabelMasksTask,
    LabelMasksAnswer,
    MaskLabel,
    VerifyTask,
    VerifyAnswer,
    SelectPoseTask,
    SelectPoseAnswer,
    ParseInstructionTask,
    ParseInstructionAnswer,
    InferTargetsTask,
    InferTargetsAnswer,
)
from .graph import SceneGraph, GraphNode, GraphEdge

__all__ = [
    "Message", "NDArray", "Camera", "ErrorReply", "Health", "JobEvent", "Ack",
    "AnchorPair", "RenderRequest", "RenderResult", "AlignRequest", "AlignResult", "SceneRef",
    "MaskSet", "SegmentRequest",
    "VlmTask", "VlmAnswer", "VlmRequest", "VlmResponse", "LabelMasksTask", "LabelMasksAnswer", "MaskLabel",
    "VerifyTask", "VerifyAnswer", "SelectPoseTask", "SelectPoseAnswer",
    "ParseInstructionTask", "ParseInstructionAnswer", "InferTargetsTask", "InferTargetsAnswer",
    "SceneGraph", "GraphNode", "GraphEdge",
]
