"""msgpack codec that carries numpy arrays exactly (dtype, shape, bytes) and pydantic models as dicts."""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel

from .errors import InputError

_ND_EXT = 1
_HEADER_SEP = b";"

M = TypeVar("M", bound=BaseModel)


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise InputError("object arrays cannot be encoded")
        arr = obj if obj.flags.c_contiguous else obj.copy(order="C")
        header = arr.dtype.str.encode() + _HEADER_SEP + ",".join(map(str, arr.shape)).encode()
        return msgpack.ExtType(_ND_EXT, len(header).to_bytes(2, "little") + header + arr.tobytes())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, BaseModel):
        return obj.model_dump(mode="python")
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _ND_EXT:
        return msgpack.ExtType(code, data)
    n = int.from_bytes(data[:2], "little")
    dtype_s, _, shape_s = data[2 : 2 + n].partition(_HEADER_SEP)
    shape = tuple(int(s) for s in shape_s.decode().split(",") if s)
    buf = memoryview(data)[2 + n :]
    return np.frombuffer(buf, dtype=np.dtype(dtype_s.decode())).reshape(shape)


def encode(obj: Any) -> bytes:
    """Serialise plain data, numpy arrays and pydantic models to msgpack bytes."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def decode(data: bytes | bytearray | memoryview) -> Any:
    """Parse msgpack bytes back into plain data with numpy arrays (read-only views of the buffer)."""
    try:
        return msgpack.unpackb(data, ext_hook=_ext_hook, raw=False, strict_map_key=False)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
        raise InputError(f"undecodable message: {exc}") from exc


def encode_model(model: BaseModel) -> bytes:
    """Serialise a pydantic model."""
    return encode(model.model_dump(mode="python"))


def decode_model(data: bytes | bytearray | memoryview, model: type[M]) -> M:
    """Parse bytes into `model`, raising InputError with the validation problem on mismatch."""
    raw = decode(data)
    try:
        return model.model_validate(raw)
    except Exception as exc:
        raise InputError(f"message does not fit {model.__name__}: {exc}") from exc
