"""Gateway load: N clients polling job status and M submitting jobs for T seconds; requests/s, p50/p99, errors.

Each poller sends one status request every --poll-interval seconds (a polling client); with 0 the pollers run a
closed loop and the latency then measures the queue (N / throughput), not the service time."""

from __future__ import annotations

import argparse
import asyncio
import os
import ssl
import sys
import tempfile
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Command-line options."""
    parser.add_argument("--gateway", help="gateway base URL; without it a local stack is started")
    parser.add_argument("--token", default=os.environ.get("ASBUILT_TOKEN"), help="bearer token (or ASBUILT_TOKEN)")
    parser.add_argument("--pollers", type=int, default=200, help="concurrent status-polling clients (N)")
    parser.add_argument("--submitters", type=int, default=20, help="concurrent job-submitting clients (M)")
    parser.add_argument("--seconds", type=float, default=60.0, help="duration (T)")
    parser.add_argument("--poll-interval", type=float, default=1.0,
                        help="seconds each poller waits between status requests (0: closed loop, as fast as answered)")
    parser.add_argument("--submit-interval", type=float, default=1.0, help="seconds each submitter waits between jobs")
    parser.add_argument("--splat", type=Path, help="splat for the scan the jobs use (default: a small generated one)")
    parser.add_argument("--cloud", type=Path, help="cloud for that scan (default: a small generated one)")


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def _tiny_scan(folder: Path) -> tuple[Path, Path]:
    """A 64-Gaussian splat and a 500-point cloud (binary PLY), enough for the gateway to accept."""
    import numpy as np

    rng = np.random.default_rng(0)
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
             "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    g = np.zeros((64, len(names)), "<f4")
    g[:, :3] = rng.uniform(0, 4, (64, 3))
    g[:, 10:13] = -3.0
    g[:, 13] = 1.0
    head = "ply\nformat binary_little_endian 1.0\nelement vertex 64\n" + "".join(f"property float {n}\n" for n in names) + "end_header\n"
    splat = folder / "splat.ply"
    splat.write_bytes(head.encode() + g.tobytes())
    pts = rng.uniform(0, 4, (500, 3)).astype("<f4")
    cloud = folder / "cloud.ply"
    cloud.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 500\nproperty float x\nproperty float y\n"
                      b"property float z\nend_header\n" + pts.tobytes())
    return splat, cloud


async def _load(url: str, args: argparse.Namespace, scan_id: str, job_id: str) -> dict:
    import httpx

    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    stats: dict[str, dict] = {k: {"lat": [], "codes": {}, "errors": 0} for k in ("status", "submit")}
    deadline = time.perf_counter() + args.seconds

    tls = ssl.create_default_context()

    def client() -> "httpx.AsyncClient":
        """One connection per simulated client (a shared pool would serialise them on its own lock)."""
        return httpx.AsyncClient(base_url=url, headers=headers, timeout=30, verify=tls, limits=httpx.Limits(max_connections=1))

    async def one(c, kind: str, method: str, path: str, **kw) -> None:
        t0 = time.perf_counter()
        try:
            r = await c.request(method, path, **kw)
            s = stats[kind]
            s["lat"].append(time.perf_counter() - t0)
            s["codes"][r.status_code] = s["codes"].get(r.status_code, 0) + 1
        except httpx.HTTPError:
            stats[kind]["errors"] += 1

    async def poller() -> None:
        async with client() as c:
            await asyncio.sleep(args.poll_interval * (id(c) % 997) / 997)
            while time.perf_counter() < deadline:
                await one(c, "status", "GET", f"/v1/jobs/{job_id}")
                await asyncio.sleep(args.poll_interval)

    async def submitter() -> None:
        async with client() as c:
            while time.perf_counter() < deadline:
                await one(c, "submit", "POST", "/v1/processes/segment/execution", json={"inputs": {"scan": scan_id}})
                await asyncio.sleep(args.submit_interval)

    t0 = time.perf_counter()
    await asyncio.gather(*(poller() for _ in range(args.pollers)), *(submitter() for _ in range(args.submitters)))
    elapsed = time.perf_counter() - t0
    return {"elapsed": elapsed, **stats}


STATUS_ROUTE = 'route="/v1/jobs/{job_id}"'


def _server_buckets(client) -> dict[float, float]:
    """Cumulative counts of the gateway's own duration histogram for GET /v1/jobs/{job_id}, by upper bound (s)."""
    out: dict[float, float] = {}
    r = client.get("/metrics")
    if r.status_code != 200:
        return out
    for line in r.text.splitlines():
        if line.startswith("asbuilt_gateway_request_seconds_bucket") and STATUS_ROUTE in line and 'method="GET"' in line:
            le = line.split('le="', 1)[1].split('"', 1)[0]
            out[float("inf") if le == "+Inf" else float(le)] = float(line.rsplit(" ", 1)[1])
    return out


def _bucket_quantile(before: dict[float, float], after: dict[float, float], q: float) -> float:
    """Upper bound (s) of the histogram bucket holding quantile q of the requests between two scrapes."""
    bounds = sorted(after)
    total = after.get(float("inf"), 0.0) - before.get(float("inf"), 0.0)
    if total <= 0:
        return float("nan")
    for b in bounds:
        if after[b] - before.get(b, 0.0) >= q * total:
            return b
    return float("inf")


def bench(url: str, args: argparse.Namespace) -> dict:
    """Upload one scan, start one job to poll, then run the load; returns the figures."""
    import httpx

    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    with tempfile.TemporaryDirectory() as tmp, httpx.Client(base_url=url, headers=headers, timeout=30) as c:
        splat, cloud = (args.splat, args.cloud) if args.splat and args.cloud else _tiny_scan(Path(tmp))
        with splat.open("rb") as s, cloud.open("rb") as cl:
            r = c.post("/v1/scans", files={"splat": (splat.name, s), "cloud": (cloud.name, cl)})
        r.raise_for_status()
        scan_id = r.json()["id"]
        r = c.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan_id}})
        if r.status_code != 201:
            raise RuntimeError(f"cannot start the job to poll: {r.status_code} {r.text[:200]}")
        job_id = r.json()["jobID"]
        before = _server_buckets(c)
        res = asyncio.run(_load(url, args, scan_id, job_id))
        after = _server_buckets(c)
    res["server"] = {"p50": _bucket_quantile(before, after, 0.5), "p99": _bucket_quantile(before, after, 0.99)}
    return res


def report(res: dict, out=sys.stdout) -> bool:
    """Print the table; True when no 5xx and status p99 < 100 ms."""
    ok = True
    out.write(f"{'kind':8} {'requests':>9} {'req/s':>8} {'p50 ms':>8} {'p99 ms':>8} {'2xx':>7} {'4xx':>6} {'429':>6} {'5xx':>5} {'errors':>6}\n")
    for kind in ("status", "submit"):
        s = res[kind]
        n = len(s["lat"])
        codes = s["codes"]
        c2 = sum(v for k, v in codes.items() if 200 <= k < 300)
        c4 = sum(v for k, v in codes.items() if 400 <= k < 500)
        c5 = sum(v for k, v in codes.items() if k >= 500)
        p50, p99 = _pct(s["lat"], 0.5) * 1000, _pct(s["lat"], 0.99) * 1000
        out.write(f"{kind:8} {n:9d} {n / res['elapsed']:8.1f} {p50:8.1f} {p99:8.1f} {c2:7d} {c4:6d} {codes.get(429, 0):6d} {c5:5d} {s['errors']:6d}\n")
        ok &= c5 == 0 and s["errors"] == 0
        if kind == "status":
            ok &= p99 < 100
    server = res.get("server", {})
    if server:
        out.write(f"status time inside the gateway (histogram bucket bounds): p50 <= {server['p50'] * 1000:g} ms, "
                  f"p99 <= {server['p99'] * 1000:g} ms\n")
    out.write(f"target (no 5xx, status p99 < 100 ms as seen by the clients): {'met' if ok else 'NOT met'}\n")
    return ok


def run(args: argparse.Namespace) -> int:
    """Run against --gateway or a local stack it starts."""
    if args.gateway:
        res = bench(args.gateway.rstrip("/"), args)
    else:
        import socket

        from asbuilt.cli.stack import Stack

        def port() -> int:
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                return s.getsockname()[1]

        with Stack(vlm_workers=1, gateway_port=port(), router_port=port()) as stack:
            res = bench(stack.gateway_url, args)
    return 0 if report(res) else 1
