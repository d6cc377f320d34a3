"""Minimal PLY header parser and vertex-element reader with size checks (binary LE/BE and ASCII)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asbuilt.core.errors import DataError

PLY_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
"""PLY scalar type name -> numpy dtype code (without byte order)."""

MAX_HEADER_BYTES = 1 << 20


@dataclass
class PlyElement:
    """One `element` of a PLY header: name, count and (name, dtype code, is_list) properties."""

    name: str
    count: int
    properties: list[tuple[str, str, bool]] = field(default_factory=list)

    @property
    def has_list(self) -> bool:
        return any(p[2] for p in self.properties)

    def names(self) -> list[str]:
        return [p[0] for p in self.properties]


@dataclass
class PlyHeader:
    """Parsed PLY header: format ('ascii', 'binary_little_endian', 'binary_big_endian'), elements,
    comment lines and the byte offset where the body starts."""

    format: str
    elements: list[PlyElement]
    comments: list[str]
    body_offset: int

    def element(self, name: str) -> PlyElement | None:
        return next((e for e in self.elements if e.name == name), None)


def read_header(path: str | os.PathLike) -> PlyHeader:
    """Parse the header of a PLY file; DataError for anything that is not a well-formed PLY header."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(MAX_HEADER_BYTES)
    except OSError as exc:
        raise DataError(path, f"cannot open: {exc.strerror or exc}") from exc
    if not head.startswith(b"ply"):
        raise DataError(path, "not a PLY file (missing 'ply' magic)")
    end = head.find(b"end_header")
    if end < 0:
        raise DataError(path, "PLY header has no end_header line (truncated or not a PLY file)")
    nl = head.find(b"\n", end)
    if nl < 0:
        raise DataError(path, "PLY header is truncated after end_header")
    body_offset = nl + 1
    text = head[:end].decode("ascii", errors="replace")
    fmt = ""
    elements: list[PlyElement] = []
    comments: list[str] = []
    for raw in text.splitlines()[1:]:
        line = raw.strip()
        if not line:
            continue
        words = line.split()
        kw = words[0]
        if kw == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise DataError(path, f"unsupported PLY format line {line!r}")
            fmt = words[1]
        elif kw in ("comment", "obj_info"):
            comments.append(line.partition(" ")[2])
        elif kw == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise DataError(path, f"malformed PLY element line {line!r}")
            elements.append(PlyElement(words[1], int(words[2])))
        elif kw == "property":
            if not elements:
                raise DataError(path, f"PLY property before any element: {line!r}")
            if len(words) == 5 and words[1] == "list":
                if words[2] not in PLY_TYPES or words[3] not in PLY_TYPES:
                    raise DataError(path, f"unknown PLY type in {line!r}")
                elements[-1].properties.append((words[4], PLY_TYPES[words[3]], True))
            elif len(words) == 3 and words[1] in PLY_TYPES:
                elements[-1].properties.append((words[2], PLY_TYPES[words[1]], False))
            else:
                raise DataError(path, f"malformed PLY property line {line!r}")
        else:
            raise DataError(path, f"unknown PLY header keyword {kw!r}")
    if not fmt:
        raise DataError(path, "PLY header has no format line")
    return PlyHeader(fmt, elements, comments, body_offset)


def _byte_order(fmt: str) -> str:
    return "<" if fmt == "binary_little_endian" else ">"


def element_dtype(header: PlyHeader, element: PlyElement) -> np.dtype:
    """Structured dtype of one fixed-size element record in the file's byte order."""
    bo = _byte_order(header.format)
    return np.dtype([(name, bo + code) for name, code, _ in element.properties])


def check_binary_size(path: Path, header: PlyHeader, element_name: str) -> None:
    """Raise DataError when a binary PLY is shorter than its header promises (up to and including
    `element_name`, or the whole file when every element has fixed-size records)."""
    if header.format == "ascii":
        return
    size = path.stat().st_size
    need = header.body_offset
    for el in header.elements:
        if el.has_list:
            break
        need += el.count * element_dtype(header, el).itemsize
        if el.name == element_name:
            break
    if size < need:
        raise DataError(path, f"truncated PLY: {size} bytes, header needs at least {need}")


def read_element(path: str | os.PathLike, header: PlyHeader, name: str = "vertex") -> np.ndarray:
    """Read one fixed-size element as a structured array (native byte order); DataError when the element is
    missing, has list properties, follows a list element in a binary file, or the file is truncated."""
    path = Path(path)
    el = header.element(name)
    if el is None:
        raise DataError(path, f"PLY has no '{name}' element")
    if el.has_list:
        raise DataError(path, f"PLY '{name}' element has list properties; only scalar properties are supported")
    dtype = element_dtype(header, el)
    if header.format == "ascii":
        return _read_ascii(path, header, el, dtype)
    offset = header.body_offset
    for other in header.elements:
        if other is el:
            break
        if other.has_list:
            raise DataError(path, f"PLY element '{other.name}' with list properties precedes '{name}'")
        offset += other.count * element_dtype(header, other).itemsize
    check_binary_size(path, header, name)
    with open(path, "rb") as f:
        f.seek(offset)
        buf = f.read(el.count * dtype.itemsize)
    if len(buf) < el.count * dtype.itemsize:
        raise DataError(path, f"truncated PLY: '{name}' needs {el.count * dtype.itemsize} bytes, found {len(buf)}")
    arr = np.frombuffer(buf, dtype=dtype, count=el.count)
    return arr.astype(dtype.newbyteorder("="), copy=True)


def _read_ascii(path: Path, header: PlyHeader, el: PlyElement, dtype: np.dtype) -> np.ndarray:
    with open(path, "rb") as f:
        f.seek(header.body_offset)
        lines = f.read().splitlines()
    start = 0
    for other in header.elements:
        if other is el:
            break
        start += other.count
    rows = [ln for ln in lines[start:start + el.count]]
    if len(rows) < el.count:
        raise DataError(path, f"truncated ASCII PLY: '{el.name}' has {len(rows)} of {el.count} lines")
    nprop = len(el.properties)
    tokens = b" ".join(rows).split()
    if len(tokens) != el.count * nprop:
        raise DataError(path, f"ASCII PLY '{el.name}': expected {el.count * nprop} values, found {len(tokens)}")
    try:
        values = np.array(tokens, dtype=np.float64).reshape(el.count, nprop)
    except ValueError as exc:
        raise DataError(path, f"ASCII PLY '{el.name}' holds a non-numeric value") from exc
    out = np.empty(el.count, dtype=dtype.newbyteorder("="))
    for i, (pname, _, _) in enumerate(el.properties):
        out[pname] = values[:, i]
    return out


_NUMPY_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
                 "f4": "float", "f8": "double"}


def ply_bytes(vertices: np.ndarray, comments: list[str] = ()) -> tuple[bytes, bytes]:
    """Header and little-endian body of a binary PLY with one 'vertex' element from a structured array."""
    lines = ["ply", "format binary_little_endian 1.0"]
    for c in comments:
        if "\n" in c or "\r" in c:
            raise ValueError("PLY comment must be one line")
        lines.append(f"comment {c}")
    lines.append(f"element vertex {len(vertices)}")
    le_fields = []
    for name in vertices.dtype.names:
        code = vertices.dtype[name].str[1:]
        lines.append(f"property {_NUMPY_TO_PLY[code]} {name}")
        le_fields.append((name, "<" + code))
    lines.append("end_header")
    body = vertices.astype(np.dtype(le_fields), copy=False).tobytes()
    return ("\n".join(lines) + "\n").encode("ascii"), body
