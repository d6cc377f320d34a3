"""msgpack codec that carries numpy arrays exactly (dtype, shape, bytes) and pydantic models as dicts.

Wire format: b"ASB1" + uint32 little-endian header length + msgpack header + array buffers. Arrays sit out of
band after the header (8-byte aligned), each referenced from the header by an ext record (dtype, shape, offset,
nbytes), so a frame costs one copy to encode and none to decode."""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel

from .errors import InputError

MAGIC = b"ASB1"
_ND_EXT = 1
_ALIGN = 8

M = TypeVar("M", bound=BaseModel)


class _Packer:
    """Collects array buffers while msgpack walks the structure."""

    def __init__(self) -> None:
        self.buffers: list[memoryview | bytes] = []
        self.offset = 0

    def default(self, obj: Any) -> Any:
        if isinstance(obj, np.ndarray):
            if obj.dtype.hasobject:
                raise InputError("object arrays cannot be encoded")
            arr = obj if obj.flags.c_contiguous else obj.copy(order="C")
            nbytes = arr.nbytes
            ref = msgpack.packb([arr.dtype.str, list(arr.shape), self.offset, nbytes])
            if nbytes:
                self.buffers.append(memoryview(arr.reshape(-1).view(np.uint8)))
            pad = (-nbytes) % _ALIGN
            if pad:
                self.buffers.append(b"\0" * pad)
            self.offset += nbytes + pad
            return msgpack.ExtType(_ND_EXT, ref)
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, BaseModel):
            return obj.model_dump(mode="python")
        if isinstance(obj, (set, frozenset)):
            return sorted(obj)
        raise TypeError(f"cannot encode {type(obj).__name__}")


def encode(obj: Any) -> bytes:
    """Serialise plain data, numpy arrays and pydantic models to bytes."""
    packer = _Packer()
    header = msgpack.packb(obj, default=packer.default, use_bin_type=True)
    pad = (-(len(MAGIC) + 4 + len(header))) % _ALIGN
    return b"".join([MAGIC, len(header).to_bytes(4, "little"), header, b"\0" * pad, *packer.buffers])


def decode(data: bytes | bytearray | memoryview) -> Any:
    """Parse bytes back into plain data with numpy arrays (read-only views of `data`)."""
    view = memoryview(data)
    if len(view) < 8 or bytes(view[:4]) != MAGIC:
        raise InputError("undecodable message: not an asbuilt frame")
    hlen = int.from_bytes(view[4:8], "little")
    body = view[8 + hlen + (-(8 + hlen)) % _ALIGN :]
    if len(view) < 8 + hlen:
        raise InputError("undecodable message: truncated header")

    def ext_hook(code: int, raw: bytes) -> Any:
        if code != _ND_EXT:
            return msgpack.ExtType(code, raw)
        dtype_s, shape, offset, nbytes = msgpack.unpackb(raw)
        if offset + nbytes > len(body):
            raise ValueError("array buffer out of range")
        dtype = np.dtype(dtype_s)
        arr = np.frombuffer(body, dtype=dtype, count=nbytes // dtype.itemsize if dtype.itemsize else 0, offset=offset)
        return arr.reshape(shape)

    try:
        return msgpack.unpackb(view[8 : 8 + hlen], ext_hook=ext_hook, raw=False, strict_map_key=False)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as exc:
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
