"""Base model (frozen, strict about unknown fields) and the numpy array field type."""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, PlainSerializer, PlainValidator, WithJsonSchema


def _to_array(v: Any) -> np.ndarray:
    if isinstance(v, np.ndarray):
        return v
    if isinstance(v, dict) and {"dtype", "shape", "data"} <= set(v):
        return np.asarray(v["data"], dtype=v["dtype"]).reshape(v["shape"])
    return np.asarray(v)


def _array_json(v: np.ndarray) -> dict:
    return {"dtype": v.dtype.str, "shape": list(v.shape), "data": v.tolist()}


NDArray = Annotated[
    np.ndarray,
    PlainValidator(_to_array),
    PlainSerializer(_array_json, when_used="json"),
    WithJsonSchema(
        {
            "type": "object",
            "properties": {"dtype": {"type": "string"}, "shape": {"type": "array"}, "data": {"type": "array"}},
            "required": ["dtype", "shape", "data"],
        }
    ),
]
"""A numpy array; kept exact over msgpack, a {dtype, shape, data} object in JSON."""


class Message(BaseModel):
    """Base of every bus message: immutable, unknown fields rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)
