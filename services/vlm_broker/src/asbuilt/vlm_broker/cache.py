"""A thread-safe LRU of answers keyed by the hash of the encoded task."""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from typing import Generic, TypeVar

from pydantic import BaseModel

from asbuilt.core import codec

V = TypeVar("V")


def task_key(task: BaseModel) -> str:
    """sha256 hex of the msgpack encoding of a task (arrays by dtype, shape and bytes)."""
    return hashlib.sha256(codec.encode_model(task)).hexdigest()


class LruCache(Generic[V]):
    """At most `capacity` entries; the least recently used goes first. capacity 0 keeps nothing."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._data: OrderedDict[str, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: str) -> V | None:
        with self._lock:
            if key not in self._data:
                return None
            self._data.move_to_end(key)
            return self._data[key]

    def put(self, key: str, value: V) -> None:
        if self.capacity <= 0:
            return
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.capacity:
                self._data.popitem(last=False)

    def __len__(self) -> int:
        return len(self._data)
