"""`asbuilt up`: start the whole stack on this machine and supervise it until Ctrl-C or SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
import threading


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `asbuilt up`."""
    parser.add_argument("--vlm-workers", type=int, default=1, help="number of VLM worker processes (default 1)")
    parser.add_argument("--port", type=int, default=8080, help="gateway port on 127.0.0.1 (default 8080)")
    parser.add_argument("--router-port", type=int, default=7447, help="zenoh router port on 127.0.0.1 (default 7447)")
    parser.add_argument("--data-dir", default=None, help="where scans, jobs and logs live (default $ASBUILT_DATA_DIR or ./.asbuilt)")
    parser.add_argument("--ready-timeout", type=float, default=90.0, help="seconds to wait for every service (default 90)")


def run(args: argparse.Namespace) -> int:
    """Start, print the gateway URL once ready, keep supervising until stopped."""
    from asbuilt.cli.stack import Stack

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    stack = Stack(
        vlm_workers=args.vlm_workers,
        gateway_port=args.port,
        router_port=args.router_port,
        data_dir=args.data_dir,
        ready_timeout_s=args.ready_timeout,
    )
    stack.start()
    try:
        body = stack.wait_ready()
        counts = ", ".join(f"{k}×{len(v['instances'])}" for k, v in sorted(body["services"].items()))
        sys.stderr.write(f"asbuilt up: ready ({counts})\n")
        print(f"gateway: {stack.gateway_url}  (docs: {stack.gateway_url}/docs, readiness: {stack.gateway_url}/readyz)", flush=True)
        stop.wait()
    finally:
        sys.stderr.write("asbuilt up: stopping\n")
        stack.stop()
    return 0
