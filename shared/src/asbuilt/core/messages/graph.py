"""Topological scene graph: instance nodes with primitives and relation edges with their evidence."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .base import Message

Relation = Literal["connects", "attached_to", "terminates_at", "ends_with", "adjacent"]


class GraphNode(Message):
    """One instance: its label and fitted primitive (plane, cylinder, box) in metres."""

    id: int
    label: str
    primitive: dict[str, Any] = Field(default_factory=dict)
    attributes: dict[str, Any] = Field(default_factory=dict)


class GraphEdge(Message):
    """A relation between two instances (or an instance and a point, target = -1), with geometric evidence."""

    source: int
    target: int
    relation: Relation
    evidence: dict[str, Any] = Field(default_factory=dict)


class SceneGraph(Message):
    """Nodes and edges of the scene."""

    nodes: list[GraphNode] = Field(default_factory=list)
    edges: list[GraphEdge] = Field(default_factory=list)
