"""gt.json helpers: run-length coding of per-point instance ids and a checked reader (docs/formats/gt.md)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from asbuilt.core.errors import DataError

FORMAT = "asbuilt-synth-gt"
VERSION = 1


def encode_ids(ids: np.ndarray) -> dict:
    """Run-length code an (N,) integer array: {"encoding": "rle", "length": N, "values": [...], "counts": [...]}."""
    ids = np.asarray(ids, dtype=np.int64).ravel()
    if len(ids) == 0:
        return {"encoding": "rle", "length": 0, "values": [], "counts": []}
    starts = np.concatenate([[0], np.flatnonzero(np.diff(ids)) + 1])
    counts = np.diff(np.concatenate([starts, [len(ids)]]))
    return {"encoding": "rle", "length": int(len(ids)), "values": ids[starts].tolist(), "counts": counts.tolist()}


def decode_ids(obj: dict | list, *, where: object = "gt.json") -> np.ndarray:
    """(N,) int32 ids from an "rle" object or a plain list; DataError naming the problem otherwise."""
    if isinstance(obj, list):
        return np.asarray(obj, dtype=np.int32)
    if not isinstance(obj, dict) or obj.get("encoding") not in ("rle", "list"):
        raise DataError(where, "instance ids must be a list or an object with encoding 'rle' or 'list'")
    if obj["encoding"] == "list":
        out = np.asarray(obj.get("values", []), dtype=np.int32)
    else:
        values, counts = obj.get("values"), obj.get("counts")
        if not isinstance(values, list) or not isinstance(counts, list) or len(values) != len(counts):
            raise DataError(where, "rle ids need 'values' and 'counts' lists of the same length")
        c = np.asarray(counts, dtype=np.int64)
        if (c < 0).any():
            raise DataError(where, "rle counts must not be negative")
        out = np.repeat(np.asarray(values, dtype=np.int32), c)
    if "length" in obj and int(obj["length"]) != len(out):
        raise DataError(where, f"ids decode to {len(out)} entries but 'length' says {obj['length']}")
    return out


def read_gt(path: str | os.PathLike) -> dict:
    """Load gt.json and decode `cloud_instance` / `splat_instance` to int32 arrays in place; DataError when the
    file is not a gt document of this format."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(path, f"cannot read ground truth JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise DataError(path, f"not a ground-truth document (expected \"format\": \"{FORMAT}\")")
    if int(doc.get("version", 0)) > VERSION:
        raise DataError(path, f"ground-truth version {doc.get('version')} is newer than supported {VERSION}")
    for key in ("instances", "topology", "cloud_instance", "splat_instance", "splat_to_cloud"):
        if key not in doc:
            raise DataError(path, f"ground truth lacks '{key}'")
    doc["cloud_instance"] = decode_ids(doc["cloud_instance"], where=path)
    doc["splat_instance"] = decode_ids(doc["splat_instance"], where=path)
    return doc
