"""PCL PCD files (ASCII, binary, binary_compressed with LZF): header parsing, size checks, field arrays."""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asbuilt.core.errors import DataError

_MAX_HEADER_LINES = 64
_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
          ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


@dataclass
class PcdHeader:
    """Parsed PCD header: per-field name, numpy dtype code and count; width x height, points, data kind,
    viewpoint (tx ty tz qw qx qy qz) and the byte offset of the body."""

    fields: list[str]
    dtypes: list[str]
    counts: list[int]
    width: int
    height: int
    points: int
    data: str
    viewpoint: tuple[float, ...]
    body_offset: int

    def record_dtype(self) -> np.dtype:
        """Little-endian structured dtype of one interleaved point record (padding fields '_' kept)."""
        return np.dtype([(self._unique(i), "<" + d, (c,) if c > 1 else ())
                         for i, (d, c) in enumerate(zip(self.dtypes, self.counts))])

    def _unique(self, i: int) -> str:
        name = self.fields[i]
        return name if self.fields.count(name) == 1 else f"{name}__{i}"


def lzf_decompress(data: bytes | memoryview, out_size: int) -> bytes:
    """Decompress an LZF stream (liblzf format) whose decompressed size is known; ValueError when corrupt."""
    src = bytes(data)
    out = bytearray(out_size)
    ip, op, n = 0, 0, len(src)
    while ip < n:
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:
            length = ctrl + 1
            if op + length > out_size or ip + length > n:
                raise ValueError("LZF literal run overflows")
            out[op:op + length] = src[ip:ip + length]
            op += length
            ip += length
            continue
        length = ctrl >> 5
        if length == 7:
            if ip >= n:
                raise ValueError("LZF stream ends inside a back-reference")
            length += src[ip]
            ip += 1
        if ip >= n:
            raise ValueError("LZF stream ends inside a back-reference")
        ref = op - ((ctrl & 0x1F) << 8) - src[ip] - 1
        ip += 1
        length += 2
        if ref < 0 or op + length > out_size:
            raise ValueError("LZF back-reference out of range")
        dist = op - ref
        if dist >= length:
            out[op:op + length] = out[ref:ref + length]
        else:
            chunk = out[ref:op]
            reps = -(-length // dist)
            out[op:op + length] = (chunk * reps)[:length]
        op += length
    if op != out_size:
        raise ValueError(f"LZF stream decompressed to {op} bytes, expected {out_size}")
    return bytes(out)


def read_pcd_header(path: str | os.PathLike) -> PcdHeader:
    """Parse a PCD header (v0.5-0.7); DataError naming the problem."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError as exc:
        raise DataError(path, f"cannot open: {exc.strerror or exc}") from exc
    entries: dict[str, list[str]] = {}
    offset = 0
    for _ in range(_MAX_HEADER_LINES):
        nl = head.find(b"\n", offset)
        if nl < 0:
            raise DataError(path, "PCD header is truncated (no DATA line)")
        line = head[offset:nl].decode("ascii", errors="replace").strip()
        offset = nl + 1
        if not line or line.startswith("#"):
            continue
        words = line.split()
        entries[words[0].upper()] = words[1:]
        if words[0].upper() == "DATA":
            break
    else:
        raise DataError(path, "not a PCD file (no DATA line in the header)")
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "DATA"):
        if key not in entries:
            raise DataError(path, f"PCD header has no {key} line")
    fields = entries["FIELDS"]
    try:
        sizes = [int(s) for s in entries["SIZE"]]
        counts = [int(c) for c in entries.get("COUNT", ["1"] * len(fields))]
        width = int(entries["WIDTH"][0])
        height = int(entries.get("HEIGHT", ["1"])[0])
        points = int(entries["POINTS"][0]) if "POINTS" in entries else width * height
        viewpoint = tuple(float(v) for v in entries.get("VIEWPOINT", ["0", "0", "0", "1", "0", "0", "0"]))
    except (ValueError, IndexError) as exc:
        raise DataError(path, f"malformed PCD header: {exc}") from exc
    types = entries["TYPE"]
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise DataError(path, "PCD header FIELDS, SIZE, TYPE and COUNT have different lengths")
    try:
        dtypes = [_TYPES[(t.upper(), s)] for t, s in zip(types, sizes)]
    except KeyError as exc:
        raise DataError(path, f"unsupported PCD field type/size {exc.args[0]}") from exc
    data = entries["DATA"][0].lower() if entries["DATA"] else ""
    if data not in ("ascii", "binary", "binary_compressed"):
        raise DataError(path, f"unsupported PCD DATA kind {data!r}")
    if points != width * height:
        raise DataError(path, f"PCD POINTS {points} differs from WIDTH x HEIGHT {width}x{height}")
    return PcdHeader(fields, dtypes, counts, width, height, points, data, viewpoint, offset)


def check_pcd_size(path: Path, h: PcdHeader) -> None:
    """Raise DataError when a binary PCD body is shorter than its header promises."""
    size = path.stat().st_size
    if h.data == "binary":
        need = h.body_offset + h.points * h.record_dtype().itemsize
        if size < need:
            raise DataError(path, f"truncated PCD: {size} bytes, header needs {need}")
    elif h.data == "binary_compressed":
        if size < h.body_offset + 8:
            raise DataError(path, "truncated PCD: compressed block sizes missing")
        with open(path, "rb") as f:
            f.seek(h.body_offset)
            comp, raw = struct.unpack("<II", f.read(8))
        expected = h.points * h.record_dtype().itemsize
        if raw != expected:
            raise DataError(path, f"PCD compressed block holds {raw} bytes, header needs {expected}")
        if size < h.body_offset + 8 + comp:
            raise DataError(path, f"truncated PCD: {size} bytes, compressed block needs {h.body_offset + 8 + comp}")


def read_pcd(path: str | os.PathLike) -> tuple[PcdHeader, dict[str, np.ndarray]]:
    """Read every field of a PCD file: name -> (points,) or (points, count) array, in file point order."""
    path = Path(path)
    h = read_pcd_header(path)
    check_pcd_size(path, h)
    rec = h.record_dtype()
    with open(path, "rb") as f:
        f.seek(h.body_offset)
        body = f.read()
    if h.data == "binary":
        arr = np.frombuffer(body, dtype=rec, count=h.points)
        out = {h.fields[i]: np.array(arr[rec.names[i]]) for i in range(len(h.fields))}
    elif h.data == "binary_compressed":
        comp, raw = struct.unpack("<II", body[:8])
        try:
            flat = lzf_decompress(memoryview(body)[8:8 + comp], raw) if raw else b""
        except ValueError as exc:
            raise DataError(path, f"corrupt PCD compressed block: {exc}") from exc
        out, pos = {}, 0
        for name, code, count in zip(h.fields, h.dtypes, h.counts):
            dt = np.dtype("<" + code)
            nbytes = h.points * count * dt.itemsize
            a = np.frombuffer(flat, dtype=dt, count=h.points * count, offset=pos)
            out.setdefault(name, a.reshape(h.points, count) if count > 1 else a.copy())
            pos += nbytes
    else:
        out = _read_ascii(path, h, body)
    return h, out


def _read_ascii(path: Path, h: PcdHeader, body: bytes) -> dict[str, np.ndarray]:
    ncols = sum(h.counts)
    lines = [ln for ln in body.splitlines() if ln.strip()]
    if len(lines) < h.points:
        raise DataError(path, f"truncated ASCII PCD: {len(lines)} of {h.points} points")
    tokens = b" ".join(lines[:h.points]).split()
    if len(tokens) != h.points * ncols:
        raise DataError(path, f"ASCII PCD: expected {h.points * ncols} values, found {len(tokens)}")
    try:
        table = np.array([t.lower() for t in tokens], dtype=np.float64).reshape(h.points, ncols)
    except ValueError as exc:
        raise DataError(path, "ASCII PCD holds a non-numeric value") from exc
    out, col = {}, 0
    for name, code, count in zip(h.fields, h.dtypes, h.counts):
        block = table[:, col:col + count]
        col += count
        if name in ("rgb", "rgba") and code == "f4":
            block = block.astype(np.float32)
        else:
            block = block.astype(code)
        out.setdefault(name, block[:, 0] if count == 1 else block)
    return out


def unpack_rgb(values: np.ndarray) -> np.ndarray:
    """(N,) packed PCL rgb/rgba (float32 bits or uint32) -> (N, 3) uint8."""
    u = np.ascontiguousarray(values).view(np.uint32) if values.dtype.itemsize == 4 else values.astype(np.uint32)
    return np.stack([(u >> 16) & 255, (u >> 8) & 255, u & 255], axis=1).astype(np.uint8)
