"""SQLite (WAL) store of scans, jobs, job events and idempotency keys; one connection guarded by a lock."""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any, Iterable

ACTIVE = ("accepted", "running")
TERMINAL = ("successful", "failed", "dismissed")

SCHEMA = """
CREATE TABLE IF NOT EXISTS scans (
    id TEXT PRIMARY KEY, project TEXT NOT NULL, created REAL NOT NULL, parts TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, project TEXT NOT NULL, process TEXT NOT NULL, scan_id TEXT NOT NULL,
    inputs TEXT NOT NULL, status TEXT NOT NULL, progress REAL NOT NULL DEFAULT 0, message TEXT NOT NULL DEFAULT '',
    created REAL NOT NULL, started REAL, finished REAL, updated REAL NOT NULL, out_dir TEXT NOT NULL,
    submit_attempts INTEGER NOT NULL DEFAULT 0, submitted REAL, unknown_since REAL, finishing INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_project ON jobs (project, created);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs (status);
CREATE TABLE IF NOT EXISTS events (
    job_id TEXT NOT NULL, seq INTEGER NOT NULL, kind TEXT NOT NULL, progress REAL NOT NULL DEFAULT 0,
    status TEXT NOT NULL DEFAULT '', message TEXT NOT NULL DEFAULT '', data TEXT NOT NULL DEFAULT '{}',
    ts REAL NOT NULL, PRIMARY KEY (job_id, seq)
);
CREATE TABLE IF NOT EXISTS idempotency (
    project TEXT NOT NULL, key TEXT NOT NULL, body_hash TEXT NOT NULL, job_id TEXT NOT NULL,
    PRIMARY KEY (project, key)
);
"""


class Database:
    """The gateway's durable state. Timestamps are UNIX seconds (float)."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._lock = threading.RLock()
        self._conn = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None, timeout=10)
        self._conn.row_factory = sqlite3.Row
        self._conn.execute("PRAGMA journal_mode=WAL")
        self._conn.execute("PRAGMA synchronous=NORMAL")
        self._conn.executescript(SCHEMA)

    def close(self) -> None:
        """Close the connection."""
        with self._lock:
            self._conn.close()

    def _all(self, sql: str, args: Iterable[Any] = ()) -> list[dict]:
        with self._lock:
            return [dict(r) for r in self._conn.execute(sql, tuple(args)).fetchall()]

    def _one(self, sql: str, args: Iterable[Any] = ()) -> dict | None:
        rows = self._all(sql, args)
        return rows[0] if rows else None

    # scans

    def add_scan(self, scan_id: str, project: str, parts: dict) -> dict:
        """Insert a scan (or return the existing one with that id)."""
        with self._lock:
            self._conn.execute(
                "INSERT OR IGNORE INTO scans (id, project, created, parts) VALUES (?, ?, ?, ?)",
                (scan_id, project, time.time(), json.dumps(parts)),
            )
        return self.scan(scan_id, project)  # type: ignore[return-value]

    def scan(self, scan_id: str, project: str) -> dict | None:
        """The scan with `scan_id` in `project`, parts decoded; None if absent or another project's."""
        row = self._one("SELECT * FROM scans WHERE id = ? AND project = ?", (scan_id, project))
        if row:
            row["parts"] = json.loads(row["parts"])
        return row

    # jobs

    def add_job(self, job: dict, idem: tuple[str, str] | None = None) -> tuple[dict, bool]:
        """Insert a job row; with idem=(key, body_hash) reuse the job of an earlier identical request.

        Returns (job, created). Raises KeyError('idempotency') when the key was used with another body."""
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                if idem is not None:
                    prev = self._conn.execute(
                        "SELECT body_hash, job_id FROM idempotency WHERE project = ? AND key = ?", (job["project"], idem[0])
                    ).fetchone()
                    if prev is not None:
                        self._conn.execute("COMMIT")
                        if prev["body_hash"] != idem[1]:
                            raise KeyError("idempotency")
                        return self.job(prev["job_id"], job["project"]), False  # type: ignore[return-value]
                cols = ", ".join(job)
                marks = ", ".join("?" for _ in job)
                values = [json.dumps(v) if k == "inputs" else v for k, v in job.items()]
                self._conn.execute(f"INSERT INTO jobs ({cols}) VALUES ({marks})", values)
                if idem is not None:
                    self._conn.execute(
                        "INSERT INTO idempotency (project, key, body_hash, job_id) VALUES (?, ?, ?, ?)",
                        (job["project"], idem[0], idem[1], job["id"]),
                    )
                self._conn.execute("COMMIT")
            except BaseException:
                if self._conn.in_transaction:
                    self._conn.execute("ROLLBACK")
                raise
        return self.job(job["id"], job["project"]), True  # type: ignore[return-value]

    def idempotent_job(self, project: str, key: str) -> tuple[str, str] | None:
        """(body_hash, job_id) recorded for an Idempotency-Key of a project, or None."""
        row = self._one("SELECT body_hash, job_id FROM idempotency WHERE project = ? AND key = ?", (project, key))
        return (row["body_hash"], row["job_id"]) if row else None

    def job(self, job_id: str, project: str | None = None) -> dict | None:
        """One job row (inputs decoded); restricted to `project` when given."""
        if project is None:
            row = self._one("SELECT * FROM jobs WHERE id = ?", (job_id,))
        else:
            row = self._one("SELECT * FROM jobs WHERE id = ? AND project = ?", (job_id, project))
        if row:
            row["inputs"] = json.loads(row["inputs"])
        return row

    def jobs(self, project: str, *, status: str | None = None, limit: int = 100, offset: int = 0) -> list[dict]:
        """A project's jobs, newest first."""
        sql = "SELECT * FROM jobs WHERE project = ?"
        args: list[Any] = [project]
        if status:
            sql += " AND status = ?"
            args.append(status)
        sql += " ORDER BY created DESC, id LIMIT ? OFFSET ?"
        rows = self._all(sql, [*args, limit, offset])
        for r in rows:
            r["inputs"] = json.loads(r["inputs"])
        return rows

    def active_jobs(self) -> list[dict]:
        """Every accepted or running job of every project."""
        rows = self._all("SELECT * FROM jobs WHERE status IN ('accepted', 'running') ORDER BY created")
        for r in rows:
            r["inputs"] = json.loads(r["inputs"])
        return rows

    def count_active(self) -> int:
        """Accepted + running jobs (the queue length)."""
        row = self._one("SELECT COUNT(*) AS n FROM jobs WHERE status IN ('accepted', 'running')")
        return int(row["n"]) if row else 0

    def counts_by_status(self) -> dict[str, int]:
        """Jobs per status, all projects."""
        return {r["status"]: int(r["n"]) for r in self._all("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")}

    def update_job(self, job_id: str, *, only_active: bool = True, **fields: Any) -> bool:
        """Set fields (and `updated`) of a job; with only_active, terminal jobs are left alone. True if changed."""
        fields["updated"] = time.time()
        sets = ", ".join(f"{k} = ?" for k in fields)
        sql = f"UPDATE jobs SET {sets} WHERE id = ?"
        if only_active:
            sql += " AND status IN ('accepted', 'running')"
        with self._lock:
            cur = self._conn.execute(sql, [*fields.values(), job_id])
            return cur.rowcount > 0

    def finish_job(self, job_id: str, status: str, message: str, *, progress: float | None = None) -> bool:
        """Move an active job to a terminal status and append the final status event, atomically."""
        now = time.time()
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                sets = "status = ?, message = ?, finished = ?, updated = ?, finishing = 0"
                args: list[Any] = [status, message, now, now]
                if progress is not None:
                    sets += ", progress = ?"
                    args.append(progress)
                cur = self._conn.execute(
                    f"UPDATE jobs SET {sets} WHERE id = ? AND status IN ('accepted', 'running')", [*args, job_id]
                )
                if cur.rowcount == 0:
                    self._conn.execute("ROLLBACK")
                    return False
                row = self._conn.execute("SELECT progress FROM jobs WHERE id = ?", (job_id,)).fetchone()
                seq = self._conn.execute("SELECT COALESCE(MAX(seq), -1) + 1 FROM events WHERE job_id = ?", (job_id,)).fetchone()[0]
                self._conn.execute(
                    "INSERT INTO events (job_id, seq, kind, progress, status, message, data, ts) VALUES (?, ?, 'status', ?, ?, ?, ?, ?)",
                    (job_id, seq, row["progress"], status, message, json.dumps({"final": True}), now),
                )
                self._conn.execute("COMMIT")
                return True
            except BaseException:
                if self._conn.in_transaction:
                    self._conn.execute("ROLLBACK")
                raise

    # events

    def add_event(self, event: dict) -> bool:
        """Store one orchestrator event unless (job_id, seq) is known or the job is unknown/terminal; True if new."""
        with self._lock:
            job = self._conn.execute("SELECT status FROM jobs WHERE id = ?", (event["job_id"],)).fetchone()
            if job is None or job["status"] in TERMINAL:
                return False
            cur = self._conn.execute(
                "INSERT OR IGNORE INTO events (job_id, seq, kind, progress, status, message, data, ts) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    event["job_id"], int(event["seq"]), event["kind"], float(event.get("progress", 0.0)),
                    event.get("status", ""), event.get("message", ""), json.dumps(event.get("data", {}), default=str),
                    float(event.get("ts") or time.time()),
                ),
            )
            return cur.rowcount > 0

    def first_missing_seq(self, job_id: str, upto: int) -> int | None:
        """The lowest of the seqs 1..upto not stored for a job, None when all are."""
        row = self._one(
            "SELECT CASE WHEN NOT EXISTS (SELECT 1 FROM events WHERE job_id = ? AND seq = 1) THEN 1 ELSE"
            " (SELECT MIN(e.seq) + 1 FROM events e WHERE e.job_id = ? AND e.seq >= 1 AND NOT EXISTS"
            " (SELECT 1 FROM events f WHERE f.job_id = e.job_id AND f.seq = e.seq + 1)) END AS seq",
            (job_id, job_id),
        )
        seq = int(row["seq"]) if row and row["seq"] is not None else 1
        return seq if seq <= upto else None

    def events(self, job_id: str, after: int = -1, limit: int = 500) -> list[dict]:
        """Events of a job with seq > after, in seq order (data decoded)."""
        rows = self._all("SELECT * FROM events WHERE job_id = ? AND seq > ? ORDER BY seq LIMIT ?", (job_id, after, limit))
        for r in rows:
            r["data"] = json.loads(r["data"])
        return rows
