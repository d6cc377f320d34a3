"""`asbuilt align`: similarity transform from a splat to a point cloud, written as alignment.json."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the align command."""
    parser.add_argument("--splat", required=True, help="3DGS scene, INRIA PLY")
    parser.add_argument("--cloud", required=True, help="point cloud: .ply, .pcd, .las, .laz or .e57")
    parser.add_argument("--anchors", help='anchors.json: {"pairs": [{"splat": [x,y,z], "cloud": [x,y,z]}, ...]}')
    parser.add_argument("--out", required=True, help="where to write alignment.json")
    parser.add_argument("--voxel", type=float, default=None, help="finest ICP voxel in metres (default: automatic)")
    parser.add_argument("--min-fitness", type=float, default=None,
                        help="fail below this share of splat points on the cloud (default 0.3)")
    parser.add_argument("--no-refine", action="store_true", help="coarse alignment only, no ICP")


def run(args: argparse.Namespace) -> int:
    """Read inputs, align, write alignment.json atomically, print a one-line summary."""
    from asbuilt.core.align import DEFAULT_MIN_FITNESS, align_splat_to_cloud, anchors_transform
    from asbuilt.core.scene import read_anchors, read_cloud, read_splat
    from asbuilt.core.scene._atomic import write_bytes_atomic

    anchors = read_anchors(args.anchors) if args.anchors else None
    if anchors:
        anchors_transform(anchors)
    splat = read_splat(args.splat)
    cloud = read_cloud(args.cloud)
    result = align_splat_to_cloud(
        splat.means, cloud.valid_xyz, anchors, voxel=args.voxel, refine=not args.no_refine,
        min_fitness=DEFAULT_MIN_FITNESS if args.min_fitness is None else args.min_fitness)
    doc = result.model_dump(mode="json")
    write_bytes_atomic(args.out, (json.dumps(doc, indent=2) + "\n").encode())
    sys.stdout.write(f"scale {result.scale:.6g}  rmse {result.rmse:.4g} m  fitness {result.fitness:.3f}  "
                     f"method {result.method}  -> {args.out}\n")
    return 0
