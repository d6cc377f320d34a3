"""`asbuilt synth --seed N --out DIR [--size small|medium]`: write a synthetic site (splat.ply, cloud.ply,
anchors.json, gt.json)."""

from __future__ import annotations

import argparse
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Seed, output folder and size."""
    parser.add_argument("--seed", type=int, required=True, help="non-negative integer; same seed, same site")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--size", choices=["small", "medium"], default="small",
                        help="small: one or two rooms (default); medium: three rooms")


def run(args: argparse.Namespace) -> int:
    """Generate and write the site; print one line per file and a category summary."""
    from collections import Counter

    from asbuilt.synth import generate_site, write_site

    t0 = time.perf_counter()
    site = generate_site(args.seed, args.size)
    paths = write_site(site, args.out)
    elapsed = time.perf_counter() - t0
    for name, path in paths.items():
        print(f"{name:13s} {path} ({path.stat().st_size / 1e6:.1f} MB)")
    counts = Counter(i["category"] for i in site.gt["instances"])
    print("instances    " + ", ".join(f"{c} {counts[c]}" for c in site.gt["categories"]))
    print(f"gaussians    {len(site.splat)}   cloud points {len(site.cloud_xyz)}   "
          f"scale {site.gt['splat_to_cloud']['scale']:.3f}   {elapsed:.1f} s")
    return 0
