"""Bus throughput and latency: 640x480 RGB + float32 depth frames, typed bus vs raw zenoh, in one run."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np

from asbuilt.core.bus import Bus, Endpoint, Topic
from asbuilt.core.messages.base import Message, NDArray
from asbuilt.core.messages.common import Ack


class Frame(Message):
    """A benchmark frame: rgb (H, W, 3) uint8 and depth_m (H, W) float32."""

    seq: int
    rgb: NDArray
    depth_m: NDArray


FRAME_ECHO = Endpoint("asbuilt/bench/typed/frame", Frame, Ack)
FRAME_TOPIC = Topic("asbuilt/bench/typed/stream", Frame)
RAW_GET = "asbuilt/bench/raw/frame"
RAW_TOPIC = "asbuilt/bench/raw/stream"
COUNT_KEY = Endpoint("asbuilt/bench/count", Ack, Ack)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the bus benchmark."""
    parser.add_argument("--frames", type=int, default=200, help="frames per measurement (default 200)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--peer", action="store_true", help=argparse.SUPPRESS)


def _peer() -> int:
    """The receiving process: answers typed and raw requests and counts streamed bytes."""
    bus = Bus("bench_peer")
    counts = {"typed": 0, "raw": 0}
    bus.serve(FRAME_ECHO, lambda f: Ack(note=str(f.seq)), inline=True)

    def _raw(query):
        query.payload.to_bytes()
        query.reply(query.key_expr, b"ok")
        query.drop()

    bus._declared.append(bus.session.declare_queryable(RAW_GET, _raw))

    def _typed_sub(frame: Frame) -> None:
        counts["typed"] += 1

    def _raw_sub(sample) -> None:
        sample.payload.to_bytes()
        counts["raw"] += 1

    bus.subscribe(FRAME_TOPIC, _typed_sub)
    bus._declared.append(bus.session.declare_subscriber(RAW_TOPIC, _raw_sub))
    bus.serve(COUNT_KEY, lambda a: Ack(note=str(counts[a.note])), inline=True)
    bus.declare_liveliness()
    stop = threading.Event()
    import signal

    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait()
    bus.close()
    return 0


def _percentiles(lat_s: list[float]) -> tuple[float, float]:
    arr = np.asarray(lat_s) * 1000
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def _wait_count(bus: Bus, kind: str, n: int, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if int(bus.request(COUNT_KEY, Ack(note=kind), timeout_s=5).note) >= n:
            return
        time.sleep(0.002)
    raise RuntimeError(f"peer saw fewer than {n} {kind} frames")


def run(args: argparse.Namespace) -> int:
    """Start a router and a peer process, then measure both paths side by side."""
    if args.peer:
        return _peer()
    from asbuilt.core.net import free_port, wait_port

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "ASBUILT_ZENOH_CONNECT": endpoint}
    os.environ["ASBUILT_ZENOH_CONNECT"] = endpoint
    router = subprocess.Popen([sys.executable, "-m", "asbuilt.core.router", "--listen", endpoint], env=env, stderr=subprocess.DEVNULL)
    peer = None
    try:
        wait_port(port)
        peer = subprocess.Popen([sys.executable, "-m", "asbuilt.cli.main", "bench", "bus", "--peer"], env=env)
        bus = Bus("bench")
        deadline = time.monotonic() + 20
        while not bus.alive("bench_peer") and time.monotonic() < deadline:
            time.sleep(0.1)
        rng = np.random.default_rng(0)
        rgb = rng.integers(0, 256, (args.height, args.width, 3), dtype=np.uint8)
        depth = rng.random((args.height, args.width), dtype=np.float32)
        frame_bytes = rgb.nbytes + depth.nbytes
        raw_payload = rgb.tobytes() + depth.tobytes()
        n = args.frames
        for i in range(10):
            bus.request(FRAME_ECHO, Frame(seq=i, rgb=rgb, depth_m=depth), timeout_s=10)
            list(bus.session.get(RAW_GET, payload=raw_payload, timeout=10))

        rows = []
        lat_typed, lat_raw = [], []
        t0 = time.perf_counter()
        for i in range(n):
            s = time.perf_counter()
            bus.request(FRAME_ECHO, Frame(seq=i, rgb=rgb, depth_m=depth), timeout_s=10)
            lat_typed.append(time.perf_counter() - s)
        typed_get = time.perf_counter() - t0
        t0 = time.perf_counter()
        for i in range(n):
            s = time.perf_counter()
            for reply in bus.session.get(RAW_GET, payload=rgb.tobytes() + depth.tobytes(), timeout=10):
                reply.ok.payload.to_bytes()
            lat_raw.append(time.perf_counter() - s)
        raw_get = time.perf_counter() - t0
        rows.append(("request/reply", typed_get, raw_get, _percentiles(lat_typed), _percentiles(lat_raw)))

        t0 = time.perf_counter()
        for i in range(n):
            bus.publish(FRAME_TOPIC, Frame(seq=i, rgb=rgb, depth_m=depth))
        _wait_count(bus, "typed", n)
        typed_put = time.perf_counter() - t0
        pub = bus.session.declare_publisher(RAW_TOPIC)
        t0 = time.perf_counter()
        for i in range(n):
            pub.put(rgb.tobytes() + depth.tobytes())
        _wait_count(bus, "raw", n)
        raw_put = time.perf_counter() - t0
        pub.undeclare()
        rows.append(("publish/subscribe", typed_put, raw_put, None, None))

        mb = frame_bytes * n / 1e6
        print(f"asbuilt bench bus: {n} frames of {args.width}x{args.height} RGB uint8 + depth float32 ({frame_bytes / 1e6:.2f} MB each)")
        print(f"{'path':<18} {'typed MB/s':>11} {'raw MB/s':>9} {'ratio':>6} {'typed p50/p99 ms':>17} {'raw p50/p99 ms':>15}")
        for name, typed_s, raw_s, lt, lr in rows:
            lat = f"{lt[0]:7.2f}/{lt[1]:7.2f}" if lt else ""
            latr = f"{lr[0]:6.2f}/{lr[1]:6.2f}" if lr else ""
            print(f"{name:<18} {mb / typed_s:>11.1f} {mb / raw_s:>9.1f} {raw_s / typed_s:>6.2f} {lat:>17} {latr:>15}")
        print("ratio = typed throughput / raw zenoh throughput (target >= 0.8); raw = the same arrays sent as")
        print("concatenated bytes with zenoh get/put, the receiver reading the payload bytes")
        bus.close()
    finally:
        for p in (peer, router):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(10)
    return 0
