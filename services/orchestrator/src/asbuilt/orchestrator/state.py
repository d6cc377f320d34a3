"""Checkpointed job state: one JSON document plus one npz of arrays, written atomically after every step."""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.core.errors import DataError

STATE_DIR = ".state"
STATE_FILE = "state.json"
EVENT_LOG = "events.jsonl"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` via a temp file in the same folder and os.replace (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write `obj` as pretty JSON atomically."""
    atomic_write_bytes(Path(path), json.dumps(obj, indent=1, default=_json_default).encode())


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


class Checkpoint:
    """The state folder of one job: `<out_dir>/.state/state.json` and `arrays-<gen>.npz`.

    The JSON names the npz generation it goes with, so a crash between the two writes leaves the
    previous consistent pair; old generations are deleted after the JSON is replaced."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir) / STATE_DIR
        self.path = self.dir / STATE_FILE

    def exists(self) -> bool:
        return self.path.is_file()

    def save(self, doc: dict, arrays: dict[str, np.ndarray]) -> None:
        """Persist `doc` (JSON-able) and `arrays` atomically; increments doc['generation']."""
        gen = int(doc.get("generation", 0)) + 1
        doc["generation"] = gen
        npz = self.dir / f"arrays-{gen}.npz"
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write_bytes(npz, buf.getvalue())
        atomic_write_json(self.path, doc)
        for old in self.dir.glob("arrays-*.npz"):
            if old != npz:
                try:
                    old.unlink()
                except FileNotFoundError:
                    pass

    def load(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The last saved (doc, arrays); DataError when the files are unreadable."""
        try:
            doc = json.loads(self.path.read_text())
            gen = int(doc["generation"])
            with np.load(self.dir / f"arrays-{gen}.npz") as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, KeyError) as exc:
            raise DataError(self.path, f"unreadable job checkpoint ({exc})") from exc
        return doc, arrays

    def log_event(self, event: dict) -> None:
        """Append one published event to the job's event log (`events.jsonl`, one JSON object per line; a line a
        crash cut short is closed first, so it costs only itself)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(event, default=_json_default) + "\n").encode()
        with (self.dir / EVENT_LOG).open("ab+") as f:
            if f.tell() > 0:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    line = b"\n" + line
            f.write(line)

    def events(self, after: int = 0, limit: int = 1000) -> list[dict]:
        """Logged events with seq > after, in seq order, at most `limit`; a line cut short by a crash is skipped."""
        try:
            lines = (self.dir / EVENT_LOG).read_text(encoding="utf-8").splitlines()
        except FileNotFoundError:
            return []
        out: dict[int, dict] = {}
        for line in lines:
            try:
                ev = json.loads(line)
                seq = int(ev["seq"])
            except (ValueError, KeyError, TypeError):
                continue
            if seq > after:
                out[seq] = ev
        return [out[k] for k in sorted(out)[:limit]]

    def asset(self, name: str) -> Path:
        """Path for a per-job file kept with the state (view images)."""
        p = self.dir / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p


def find_checkpoints(root: str | Path) -> list[Path]:
    """Every `.state/state.json` under `root` (job folders up to three levels down)."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = []
    for pattern in (f"{STATE_DIR}/{STATE_FILE}", f"*/{STATE_DIR}/{STATE_FILE}", f"*/*/{STATE_DIR}/{STATE_FILE}",
                    f"*/*/*/{STATE_DIR}/{STATE_FILE}"):
        found.extend(root.glob(pattern))
    return sorted(set(found))
