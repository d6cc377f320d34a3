"""Renderer speed: torch_cpu ms per frame and peak memory vs a per-tile Python-loop compositor."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `asbuilt bench render`."""
    parser.add_argument("--quick", action="store_true", help="short run: 20k and 150k Gaussians at 640x480 only")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    parser.add_argument("--workers", type=int, default=1,
                        help="Python threads compositing tile groups (use --threads 1 --workers 2 on busy cores)")
    parser.add_argument("--repeats", type=int, default=2, help="timed runs of the fast path, best kept")
    parser.add_argument("--chunk", type=int, default=64, help="Gaussians per tile per batched step")
    parser.add_argument("--sizes", default="", help="comma-separated Gaussian counts (default 100000,150000,1000000)")
    parser.add_argument("--sequential-budget", type=float, default=None,
                        help="seconds the sequential per-Gaussian baseline may run per line before its time is "
                             "extrapolated (default 20, --quick 5; 0 skips it)")


def run(args: argparse.Namespace) -> int:
    """Print one line per (Gaussians, resolution) with both compositors and the speed-up."""
    from asbuilt.renderer import bench

    if args.sizes:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    elif args.quick:
        sizes = [20_000, 150_000]
    else:
        sizes = [100_000, 150_000, 1_000_000]
    resolutions = [(640, 480)] if args.quick else [(640, 480), (1280, 720)]
    budget = args.sequential_budget if args.sequential_budget is not None else (5.0 if args.quick else 20.0)
    bench.run(sizes, resolutions, threads=args.threads, repeats=args.repeats, chunk=args.chunk, seq_budget_s=budget,
              workers=args.workers)
    return 0
