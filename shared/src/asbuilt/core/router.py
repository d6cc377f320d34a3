"""Runs a zenoh router in this process (zenoh's Python package in router mode) until SIGTERM/SIGINT or until
the stack that started it is gone."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from .bus import zenoh_config
from .lifetime import wait_for_stop
from .settings import BusSettings


def main(argv: list[str] | None = None) -> int:
    """Listen on the given endpoints (default tcp/127.0.0.1:7447) and route until stopped."""
    ap = argparse.ArgumentParser(prog="asbuilt-router")
    ap.add_argument("--listen", action="append", default=None, help="zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    args = ap.parse_args(argv)
    listen = args.listen or BusSettings().zenoh_connect
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh.open(zenoh_config(BusSettings(), mode="router", listen=listen))
    except zenoh.ZError as exc:
        sys.stderr.write(f"router: cannot listen on {', '.join(listen)}: {exc}\n")
        return 2
    sys.stderr.write(f"router: listening on {', '.join(listen)}\n")
    wait_for_stop(stop)
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
