"""`asbuilt segment`: upload a scan, run the segment process, follow its events, download every result file."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from asbuilt.core.net import free_port
from typing import Iterator

from asbuilt.core.errors import AsbuiltError, DeadlineExceeded, InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Command-line options."""
    parser.add_argument("--splat", required=True, type=Path, help="3DGS splat, INRIA PLY")
    parser.add_argument("--cloud", required=True, type=Path, help="point cloud: PLY, PCD, LAS/LAZ or E57")
    parser.add_argument("--anchors", type=Path, help='anchors.json {"pairs": [{"splat": [x,y,z], "cloud": [x,y,z]}, ...]}')
    parser.add_argument("--vocabulary", help="comma-separated class names (default: the standard 13)")
    parser.add_argument("--gateway", help="gateway base URL; without it a local stack is started and stopped")
    parser.add_argument("--token", default=os.environ.get("ASBUILT_TOKEN"), help="bearer token (or ASBUILT_TOKEN)")
    parser.add_argument("--out", required=True, type=Path, help="folder for the result files")
    parser.add_argument("--timeout", type=float, default=3600.0, help="give up after this many seconds")


class Bar:
    """A one-line progress bar on stderr (plain lines when stderr is not a terminal)."""

    def __init__(self, stream=sys.stderr, width: int = 30) -> None:
        self.stream = stream
        self.width = width
        self.tty = stream.isatty()
        self._last = ""

    def show(self, progress: float, message: str) -> None:
        filled = int(self.width * max(0.0, min(progress, 100.0)) / 100)
        line = f"[{'#' * filled}{'.' * (self.width - filled)}] {progress:5.1f}% {message[:70]}"
        if self.tty:
            self.stream.write("\r" + line.ljust(len(self._last)))
        elif line != self._last:
            self.stream.write(line + "\n")
        self.stream.flush()
        self._last = line

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _problem(resp) -> str:
    try:
        body = resp.json()
        return f"{resp.status_code} {body.get('title', '')}: {body.get('detail', '')}"
    except ValueError:
        return f"{resp.status_code} {resp.text[:200]}"


def _events(client, job_id: str, deadline: float) -> Iterator[dict]:
    """Events of the job's SSE stream; reconnects with Last-Event-ID when the connection drops.

    Raises DeadlineExceeded once time.monotonic() passes `deadline` (the stream sends a ping every 15 s)."""
    import httpx

    last: str | None = None
    while True:
        if time.monotonic() > deadline:
            raise DeadlineExceeded(f"job {job_id} did not finish within --timeout; it keeps running on the gateway")
        headers = {"Last-Event-ID": last} if last is not None else {}
        try:
            with client.stream("GET", f"/v1/jobs/{job_id}/events", headers=headers, timeout=httpx.Timeout(10, read=60)) as r:
                if r.status_code != 200:
                    raise AsbuiltError(f"event stream: {_problem(r)}")
                data, ev_id = [], None
                for line in r.iter_lines():
                    if time.monotonic() > deadline:
                        raise DeadlineExceeded(f"job {job_id} did not finish within --timeout; it keeps running on the gateway")
                    if line.startswith("id:"):
                        ev_id = line[3:].strip()
                    elif line.startswith("data:"):
                        data.append(line[5:].lstrip())
                    elif not line and data:
                        last = ev_id or last
                        yield json.loads("\n".join(data))
                        data = []
            return
        except (httpx.ReadTimeout, httpx.RemoteProtocolError, httpx.ConnectError):
            continue


def run_job(url: str, args: argparse.Namespace) -> int:
    """Upload, execute, follow, download against a running gateway at `url`."""
    import httpx

    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    with httpx.Client(base_url=url, headers=headers, timeout=httpx.Timeout(30, write=600)) as client:
        with contextlib.ExitStack() as files:
            parts = {"splat": (args.splat.name, files.enter_context(args.splat.open("rb")), "application/octet-stream"),
                     "cloud": (args.cloud.name, files.enter_context(args.cloud.open("rb")), "application/octet-stream")}
            if args.anchors:
                parts["anchors"] = (args.anchors.name, files.enter_context(args.anchors.open("rb")), "application/json")
            r = client.post("/v1/scans", files=parts)
        if r.status_code != 201:
            raise InputError(f"upload refused: {_problem(r)}")
        scan_id = r.json()["id"]
        inputs: dict = {"scan": scan_id}
        if args.vocabulary:
            inputs["vocabulary"] = [v.strip() for v in args.vocabulary.split(",") if v.strip()]
        r = client.post("/v1/processes/segment/execution", json={"inputs": inputs})
        if r.status_code != 201:
            raise InputError(f"job refused: {_problem(r)}")
        job_id = r.json()["jobID"]
        sys.stderr.write(f"job {job_id} on scan {scan_id}\n")
        bar = Bar()
        for ev in _events(client, job_id, time.monotonic() + args.timeout):
            if ev.get("kind") == "progress" or (ev.get("kind") == "status" and ev.get("data", {}).get("final")):
                bar.show(float(ev.get("progress", 0.0)), ev.get("message", ""))
        bar.done()
        status = client.get(f"/v1/jobs/{job_id}").json()
        if status["status"] != "successful":
            sys.stderr.write(f"job {job_id} ended {status['status']}: {status.get('message', '')}\n")
            return 1
        listing = client.get(f"/v1/jobs/{job_id}/results")
        if listing.status_code != 200:
            raise AsbuiltError(f"results: {_problem(listing)}")
        args.out.mkdir(parents=True, exist_ok=True)
        for item in listing.json()["results"]:
            target = args.out / item["name"]
            fd, tmp = tempfile.mkstemp(dir=args.out, prefix=f".{item['name']}.")
            try:
                with os.fdopen(fd, "wb") as fh, client.stream("GET", item["href"]) as resp:
                    if resp.status_code != 200:
                        raise AsbuiltError(f"download {item['name']}: {_problem(resp)}")
                    for chunk in resp.iter_bytes(1 << 20):
                        fh.write(chunk)
                os.replace(tmp, target)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            sys.stderr.write(f"  {target} ({item['bytes']} bytes)\n")
        sys.stderr.write(f"{status['message']}\n")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run against --gateway, or start a local stack for the duration of the job."""
    for name in ("splat", "cloud", "anchors"):
        path = getattr(args, name)
        if path is not None and not path.is_file():
            raise InputError(f"--{name} {path}: no such file")
    if args.gateway:
        return run_job(args.gateway.rstrip("/"), args)
    from asbuilt.cli.stack import Stack

    with Stack(vlm_workers=1, gateway_port=free_port(), router_port=free_port()) as stack:
        return run_job(stack.gateway_url, args)
