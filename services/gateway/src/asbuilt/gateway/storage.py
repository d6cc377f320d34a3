"""Content-addressed blob store (sha256) and per-job folders under the gateway's data dir."""

from __future__ import annotations

import hashlib
import os
import uuid
from pathlib import Path
from typing import BinaryIO


class BlobStore:
    """Files named by their sha256 under root/blobs/<2 hex>/<sha256><suffix>; staged in root/blobs/.staging."""

    def __init__(self, root: Path) -> None:
        self.root = root / "blobs"
        self.staging = self.root / ".staging"
        self.staging.mkdir(parents=True, exist_ok=True)

    def path_for(self, sha256: str, suffix: str) -> Path:
        """Where a blob with this hash and suffix lives."""
        return self.root / sha256[:2] / f"{sha256}{suffix}"

    def stage(self, part: str) -> "StagedFile":
        """A new temporary file to stream one upload part into."""
        return StagedFile(self.staging / f"{uuid.uuid4().hex}-{part}")

    def commit(self, staged: "StagedFile", suffix: str) -> Path:
        """Move a complete staged file to its content address (atomic os.replace); dedupes identical content."""
        final = self.path_for(staged.sha256, suffix)
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists() and final.stat().st_size == staged.size:
            staged.discard()
            return final
        os.replace(staged.path, final)
        return final


class StagedFile:
    """An upload part being written: counts bytes and hashes as chunks arrive; never held in memory whole."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: BinaryIO | None = open(path, "wb")
        self._hash = hashlib.sha256()
        self.size = 0
        self.head = b""
        self.sha256 = ""

    def write(self, chunk: bytes) -> None:
        """Append a chunk."""
        assert self._fh is not None
        self._fh.write(chunk)
        self._hash.update(chunk)
        self.size += len(chunk)
        if len(self.head) < 64:
            self.head = (self.head + chunk)[:64]

    def finish(self) -> None:
        """Flush to disk and fix the hash."""
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None
        self.sha256 = self._hash.hexdigest()

    def with_suffix(self, suffix: str) -> Path:
        """Rename the staged file so readers that dispatch on the extension see `suffix`."""
        self.finish()
        target = self.path.with_name(self.path.name + suffix)
        os.replace(self.path, target)
        self.path = target
        return target

    def discard(self) -> None:
        """Close and delete."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self.path.unlink(missing_ok=True)
