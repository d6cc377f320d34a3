"""Small real scan files for gateway tests: a 3DGS PLY splat and a PLY point cloud, written to disk."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

SPLAT_FIELDS = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
                "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]


def write_splat(path: Path, n: int = 64, seed: int = 0) -> Path:
    """An INRIA 3DGS PLY (SH degree 0) with n Gaussians in a 4 m box."""
    rng = np.random.default_rng(seed)
    v = np.zeros(n, dtype=[(f, "f4") for f in SPLAT_FIELDS])
    for axis in "xyz":
        v[axis] = rng.uniform(0, 4, n)
    for c in range(3):
        v[f"f_dc_{c}"] = rng.normal(0, 0.5, n)
    v["opacity"] = rng.normal(0, 1, n)
    for c in range(3):
        v[f"scale_{c}"] = np.log(rng.uniform(0.01, 0.1, n))
    v["rot_0"] = 1.0
    PlyData([PlyElement.describe(v, "vertex")]).write(str(path))
    return path


def write_cloud(path: Path, n: int = 500, seed: int = 1) -> Path:
    """A binary PLY point cloud with n points."""
    rng = np.random.default_rng(seed)
    v = np.zeros(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    for axis in "xyz":
        v[axis] = rng.uniform(0, 4, n)
    PlyData([PlyElement.describe(v, "vertex")]).write(str(path))
    return path


def upload(client, splat: Path, cloud: Path, anchors: Path | None = None, headers: dict | None = None):
    """POST /v1/scans with the files as multipart parts."""
    files = {"splat": (splat.name, splat.open("rb"), "application/octet-stream"),
             "cloud": (cloud.name, cloud.open("rb"), "application/octet-stream")}
    if anchors is not None:
        files["anchors"] = (anchors.name, anchors.open("rb"), "application/json")
    try:
        return client.post("/v1/scans", files=files, headers=headers or {})
    finally:
        for _, fh, _ in files.values():
            fh.close()


def new_scan(client, folder: Path, seed: int = 0, headers: dict | None = None) -> str:
    """Upload a fresh small scan; returns its id."""
    folder.mkdir(parents=True, exist_ok=True)
    splat = write_splat(folder / f"splat{seed}.ply", seed=seed)
    cloud = write_cloud(folder / f"cloud{seed}.ply", seed=seed + 1)
    r = upload(client, splat, cloud, headers=headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def wait_status(client, job_id: str, statuses: tuple[str, ...], timeout_s: float = 20.0, headers: dict | None = None) -> dict:
    """Poll a job until its status is one of `statuses`."""
    import time

    deadline = time.monotonic() + timeout_s
    body = {}
    while time.monotonic() < deadline:
        body = client.get(f"/v1/jobs/{job_id}", headers=headers or {}).json()
        if body.get("status") in statuses:
            return body
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} not in {statuses} after {timeout_s} s: {body}")


def sse_events(client, job_id: str, last_event_id: str | None = None, headers: dict | None = None) -> list[dict]:
    """Read the job's event stream to its end; returns [{"id", "event", "data"}]."""
    import json

    hdrs = dict(headers or {})
    if last_event_id is not None:
        hdrs["Last-Event-ID"] = last_event_id
    events, current = [], {}
    with client.stream("GET", f"/v1/jobs/{job_id}/events", headers=hdrs, timeout=30) as r:
        assert r.status_code == 200, r.read()
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if not line:
                if "data" in current:
                    current["data"] = json.loads(current["data"])
                    events.append(current)
                current = {}
                continue
            if line.startswith(":"):
                continue
            key, _, value = line.partition(":")
            current[key] = value[1:] if value.startswith(" ") else value
    return events
