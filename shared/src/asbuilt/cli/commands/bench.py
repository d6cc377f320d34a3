"""`asbuilt bench NAME`: dispatch to the benchmark module asbuilt.cli.bench.NAME."""

from __future__ import annotations

import argparse
import importlib
import pkgutil

from asbuilt.cli import bench as _bench_pkg


def _names() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(_bench_pkg.__path__))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One sub-command per benchmark module."""
    sub = parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name in _names():
        module = importlib.import_module(f"asbuilt.cli.bench.{name}")
        p = sub.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        module.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark."""
    return int(importlib.import_module(f"asbuilt.cli.bench.{args.bench}").run(args) or 0)
