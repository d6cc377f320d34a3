"""`asbuilt demo`: make a synthetic site, run a segment job end to end through the whole stack, write its results
and print the per-category table against the site's ground truth."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `asbuilt demo`."""
    parser.add_argument("--out", type=Path, default=Path("asbuilt-demo"), help="output folder (default ./asbuilt-demo)")
    parser.add_argument("--seed", type=int, default=7, help="seed of the synthetic site (default 7)")
    parser.add_argument("--size", choices=["small", "medium"], default="small", help="site size (default small)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="give up after this many seconds")


def run(args: argparse.Namespace) -> int:
    """Generate → stack up → upload, execute, follow → download → evaluate → print."""
    import os

    from asbuilt.cli.commands.segment import run_job
    from asbuilt.core.net import free_port
    from asbuilt.cli.stack import Stack
    from asbuilt.orchestrator.evaluate import evaluate, format_table, load_gt, load_results
    from asbuilt.orchestrator.state import atomic_write_json
    from asbuilt.synth import generate_site, write_site

    out = args.out.resolve()
    site_dir, results = out / "site", out / "results"
    sys.stderr.write(f"asbuilt demo: generating synthetic site (seed {args.seed}, {args.size}) in {site_dir}\n")
    write_site(generate_site(args.seed, args.size), site_dir)
    with Stack(vlm_workers=1, gateway_port=free_port(), router_port=free_port(), data_dir=out / ".asbuilt") as stack:
        sys.stderr.write(f"asbuilt demo: stack ready at {stack.gateway_url}\n")
        job = argparse.Namespace(splat=site_dir / "splat.ply", cloud=site_dir / "cloud.ply",
                                 anchors=site_dir / "anchors.json", vocabulary=None,
                                 token=os.environ.get("ASBUILT_TOKEN"), out=results, timeout=args.timeout)
        rc = run_job(stack.gateway_url, job)
    if rc != 0:
        return rc
    pred = load_results(results)
    report = evaluate(load_gt(site_dir / "gt.json", n_points=len(pred["instance"])), pred)
    atomic_write_json(results / "eval.json", report)
    print(format_table(report))
    print(f"report: {results / 'report.html'}")
    return 0
