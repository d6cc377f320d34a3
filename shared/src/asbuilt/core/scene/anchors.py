"""anchors.json: {"pairs": [{"splat": [x, y, z], "cloud": [x, y, z]}, ...]} reader with clear errors."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from asbuilt.core.errors import DataError
from asbuilt.core.messages.render import AnchorPair


def parse_anchors(doc: object, source: object = "anchors.json") -> list[AnchorPair]:
    """Validate a decoded anchors document; DataError(source, problem) naming the first bad entry."""
    if not isinstance(doc, dict) or "pairs" not in doc:
        raise DataError(source, 'anchors must be a JSON object with a "pairs" list')
    pairs = doc["pairs"]
    if not isinstance(pairs, list):
        raise DataError(source, '"pairs" must be a list')
    out = []
    for i, pair in enumerate(pairs):
        if not isinstance(pair, dict) or set(pair) - {"splat", "cloud"} or not {"splat", "cloud"} <= set(pair):
            raise DataError(source, f'pairs[{i}] must be an object with exactly "splat" and "cloud"')
        coords = {}
        for key in ("splat", "cloud"):
            v = pair[key]
            ok = isinstance(v, list) and len(v) == 3 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
            if not ok:
                raise DataError(source, f"pairs[{i}].{key} must be a list of 3 finite numbers, got {v!r}")
            coords[key] = tuple(float(c) for c in v)
        out.append(AnchorPair(splat=coords["splat"], cloud=coords["cloud"]))
    return out


def read_anchors(path: str | os.PathLike) -> list[AnchorPair]:
    """Read and validate an anchors.json file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataError(path, f"cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise DataError(path, "anchors file is not UTF-8 text") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(path, f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from exc
    return parse_anchors(doc, path)
