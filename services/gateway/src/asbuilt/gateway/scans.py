"""Scan uploads: multipart streamed to disk in chunks, size-limited, probed, stored content-addressed."""

from __future__ import annotations

import hashlib
import time

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from python_multipart.multipart import MultipartParser, parse_options_header

from asbuilt.core.errors import DataError
from asbuilt.core.logging import get_logger

from . import probe
from .auth import project
from .problems import Problem, not_found
from .storage import StagedFile

log = get_logger(__name__)
router = APIRouter(tags=["scans"])

PARTS = ("splat", "cloud", "anchors")
REQUIRED = ("splat", "cloud")

UPLOAD_SCHEMA = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["splat", "cloud"],
                    "properties": {
                        "splat": {"type": "string", "format": "binary", "description": "INRIA 3DGS PLY"},
                        "cloud": {"type": "string", "format": "binary", "description": "PLY, PCD, LAS/LAZ or E57"},
                        "anchors": {"type": "string", "format": "binary", "description": "anchors.json"},
                    },
                }
            }
        },
    }
}


def _too_large(limit: int) -> Problem:
    return Problem(413, "upload-too-large", "Upload too large", f"the upload exceeds the limit of {limit} bytes", limit=limit)


def _bad_part(part: str, problem: str) -> Problem:
    return Problem(422, "invalid-scan", "Invalid scan file", f"{part}: {problem}", part=part, problem=problem)


class _Receiver:
    """Callbacks for python-multipart: one StagedFile per part, total size checked on every chunk."""

    def __init__(self, gw, limit: int) -> None:
        self.gw = gw
        self.limit = limit
        self.total = 0
        self.parts: dict[str, tuple[StagedFile, str]] = {}
        self.error: Problem | None = None
        self._headers: dict[str, bytes] = {}
        self._field = b""
        self._value = b""
        self._current: StagedFile | None = None

    def callbacks(self) -> dict:
        return {
            "on_part_begin": self._part_begin,
            "on_header_field": lambda d, s, e: self._add("_field", d[s:e]),
            "on_header_value": lambda d, s, e: self._add("_value", d[s:e]),
            "on_header_end": self._header_end,
            "on_headers_finished": self._headers_done,
            "on_part_data": self._data,
            "on_part_end": self._part_end,
        }

    def _add(self, attr: str, data: bytes) -> None:
        setattr(self, attr, getattr(self, attr) + data)

    def _part_begin(self) -> None:
        self._headers = {}
        self._field = b""
        self._value = b""

    def _header_end(self) -> None:
        self._headers[self._field.decode("latin-1").lower()] = self._value
        self._field = b""
        self._value = b""

    def _headers_done(self) -> None:
        if self.error:
            return
        _, params = parse_options_header(self._headers.get("content-disposition", b""))
        name = params.get(b"name", b"").decode("utf-8", "replace")
        filename = params.get(b"filename", b"").decode("utf-8", "replace")
        if name not in PARTS:
            self.error = Problem(
                422, "invalid-scan", "Invalid scan upload", f"unexpected part {name!r}; expected splat, cloud, anchors", part=name
            )
            return
        if name in self.parts:
            self.error = _bad_part(name, "the part is given twice")
            return
        self._current = self.gw.blobs.stage(name)
        self.parts[name] = (self._current, filename)

    def _data(self, data: bytes, start: int, end: int) -> None:
        if self.error or self._current is None:
            return
        self.total += end - start
        if self.total > self.limit:
            self.error = _too_large(self.limit)
            return
        self._current.write(data[start:end])

    def _part_end(self) -> None:
        if self._current is not None:
            self._current.finish()
        self._current = None

    def discard(self) -> None:
        for staged, _ in self.parts.values():
            staged.discard()


async def _receive(request: Request, gw) -> _Receiver:
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or not params.get(b"boundary"):
        raise Problem(415, "unsupported-media-type", "Unsupported media type", "send the scan as multipart/form-data with parts splat, cloud and optional anchors")
    limit = gw.settings.max_upload_bytes
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limit + 64 * 1024:
        raise _too_large(limit)
    rx = _Receiver(gw, limit)
    parser = MultipartParser(params[b"boundary"], rx.callbacks())
    try:
        async for chunk in request.stream():
            await run_in_threadpool(parser.write, chunk)
            if rx.error:
                break
        if not rx.error:
            await run_in_threadpool(parser.finalize)
    except Exception as exc:
        rx.discard()
        if isinstance(exc, Problem):
            raise
        raise Problem(400, "malformed-multipart", "Malformed multipart body", str(exc) or type(exc).__name__) from exc
    if rx.error:
        rx.discard()
        raise rx.error
    return rx


def _check_part(part: str, staged: StagedFile, filename: str) -> tuple[str, dict]:
    """(format, probe info) of one complete part; raises a 422 Problem naming the part."""
    if staged.size == 0:
        raise _bad_part(part, "the file is empty")
    fmt = probe.sniff(staged.head, filename)
    try:
        if part == "splat":
            if fmt != "ply":
                raise _bad_part(part, "not a PLY file (a 3DGS splat must be an INRIA PLY starting with 'ply')")
            return fmt, probe.probe_splat(staged.with_suffix(".ply"))
        if part == "cloud":
            if fmt not in probe.CLOUD_FORMATS:
                raise _bad_part(part, "not a point cloud in a known format (PLY, PCD, LAS/LAZ, E57)")
            return fmt, probe.probe_cloud(staged.with_suffix(probe.CLOUD_FORMATS[fmt]))
        if fmt != "json":
            raise _bad_part(part, "anchors must be a JSON object {\"pairs\": [...]}")
        return fmt, probe.check_anchors(staged.with_suffix(".json"))
    except DataError as exc:
        raise _bad_part(part, exc.problem) from exc


def _store(gw, proj: str, rx: _Receiver) -> dict:
    """Probe every part, then commit them all to the blob store and record the scan (nothing kept on error)."""
    missing = [p for p in REQUIRED if p not in rx.parts]
    if missing:
        raise _bad_part(missing[0], "the part is missing")
    checked = {part: _check_part(part, staged, filename) for part, (staged, filename) in rx.parts.items()}
    parts = {}
    for part, (staged, filename) in rx.parts.items():
        fmt, info = checked[part]
        suffix = ".json" if part == "anchors" else probe.CLOUD_FORMATS.get(fmt, ".ply")
        path = gw.blobs.commit(staged, suffix)
        parts[part] = {"sha256": staged.sha256, "bytes": staged.size, "format": fmt, "filename": filename,
                       "path": str(path), "info": info}
    key = "|".join([proj] + [parts[p]["sha256"] if p in parts else "" for p in PARTS])
    scan_id = "scan-" + hashlib.sha256(key.encode()).hexdigest()[:24]
    return gw.db.add_scan(scan_id, proj, parts)


def scan_body(row: dict) -> dict:
    """The public JSON of a scan (no server paths)."""
    parts = {
        name: {k: v for k, v in part.items() if k != "path"} for name, part in row["parts"].items()
    }
    return {
        "id": row["id"],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(row["created"])),
        **{p: parts.get(p) for p in PARTS},
        "links": [{"href": f"/v1/scans/{row['id']}", "rel": "self", "type": "application/json"}],
    }


@router.post(
    "/v1/scans",
    status_code=201,
    summary="Upload a scan: splat (3DGS PLY), cloud (PLY/PCD/LAS/LAZ/E57), optional anchors.json",
    openapi_extra=UPLOAD_SCHEMA,
    responses={413: {"description": "too large"}, 415: {"description": "not multipart"}, 422: {"description": "a part is broken"}},
)
async def upload_scan(request: Request, proj: str = Depends(project)) -> JSONResponse:
    gw = request.app.state.gw
    rx = await _receive(request, gw)
    try:
        row = await run_in_threadpool(_store, gw, proj, rx)
    finally:
        rx.discard()
    log.info("scan stored", extra={"fields": {"scan_id": row["id"], "project": proj}})
    return JSONResponse(scan_body(row), status_code=201, headers={"Location": f"/v1/scans/{row['id']}"})


@router.get("/v1/scans/{scan_id}", summary="A scan's parts (hash, size, format, probe info)")
async def get_scan(scan_id: str, request: Request, proj: str = Depends(project)) -> dict:
    row = request.app.state.gw.db.scan(scan_id, proj)
    if row is None:
        raise not_found("scan", scan_id)
    return scan_body(row)
