"""Alignment time and peak memory: a synthetic room scan (default 1M points) against a splat in another frame."""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the alignment benchmark."""
    parser.add_argument("--points", type=int, default=1_000_000, help="cloud points (default 1,000,000)")
    parser.add_argument("--splat-points", type=int, default=300_000, help="splat centres (default 300,000)")
    parser.add_argument("--mode", choices=["auto", "anchors", "both"], default="both")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--child", choices=["auto", "anchors"], help=argparse.SUPPRESS)


def _surfaces(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points (metres) on a 12 x 9 x 3.5 m room: floor, ceiling strip, three walls, boxes, pipes."""
    rects = [  # origin, u, v
        ([0, 0, 0], [12, 0, 0], [0, 9, 0]), ([0, 0, 3.5], [12, 0, 0], [0, 3, 0]),
        ([0, 0, 0], [12, 0, 0], [0, 0, 3.5]), ([0, 0, 0], [0, 9, 0], [0, 0, 3.5]), ([12, 0, 0], [0, 9, 0], [0, 0, 3.5]),
    ]
    for lo, hi in (([1, 1, 0], [2.5, 2, 1]), ([7, 5, 0], [8, 8, 2.2]), ([4, 0, 0], [5.2, 0.6, 1.4])):
        lo, hi = np.array(lo, float), np.array(hi, float)
        d = hi - lo
        for ax in range(3):
            o1, o2 = [i for i in range(3) if i != ax]
            u, v = np.zeros(3), np.zeros(3)
            u[o1], v[o2] = d[o1], d[o2]
            for side in (lo[ax], hi[ax]):
                o = lo.copy()
                o[ax] = side
                rects.append((o, u, v))
    areas = np.array([np.linalg.norm(np.cross(u, v)) for _, u, v in rects])
    pipes = [([0.3, 0.3, 3.0], [11.5, 0.3, 3.0], 0.1), ([9.5, 0.3, 3.0], [9.5, 8.0, 3.0], 0.07),
             ([3.0, 6.0, 0.0], [3.0, 6.0, 3.4], 0.2)]
    pipe_areas = np.array([2 * np.pi * r * np.linalg.norm(np.subtract(b, a)) for a, b, r in pipes])
    weights = np.concatenate([areas, pipe_areas])
    counts = rng.multinomial(n, weights / weights.sum())
    out = []
    for (o, u, v), k in zip(rects, counts[: len(rects)]):
        a, b = rng.uniform(0, 1, (2, k))
        out.append(np.asarray(o, float) + a[:, None] * np.asarray(u, float) + b[:, None] * np.asarray(v, float))
    for (p0, p1, r), k in zip(pipes, counts[len(rects):]):
        p0, p1 = np.array(p0, float), np.array(p1, float)
        axis = (p1 - p0) / np.linalg.norm(p1 - p0)
        t = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
        t /= np.linalg.norm(t)
        w = np.cross(axis, t)
        s, th = rng.uniform(0, np.linalg.norm(p1 - p0), k), rng.uniform(0, 2 * np.pi, k)
        out.append(p0 + s[:, None] * axis + r * (np.cos(th)[:, None] * t + np.sin(th)[:, None] * w))
    return np.concatenate(out)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _child(args: argparse.Namespace) -> int:
    from scipy.spatial.transform import Rotation

    from asbuilt.core.align import align_splat_to_cloud

    rng = np.random.default_rng(args.seed)
    cloud = _surfaces(rng, args.points) + rng.normal(0, 0.005, (args.points, 3))
    world = _surfaces(rng, args.splat_points) + rng.normal(0, 0.01, (args.splat_points, 3))
    rot = Rotation.random(random_state=args.seed).as_matrix()
    scale, shift = 0.37, np.array([3.0, -1.0, 2.0])
    splat = scale * world @ rot.T + shift
    anchors = None
    if args.child == "anchors":
        idx = rng.choice(len(world), 4, replace=False)
        anchors = [(splat[i], world[i] + rng.normal(0, 0.02, 3)) for i in idx]
    rss_inputs = _rss_mb()
    t0, c0 = time.perf_counter(), time.process_time()
    res = align_splat_to_cloud(splat, cloud, anchors)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    r_est = np.array(res.rotation)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(r_est @ rot) - 1) / 2, -1, 1))))
    t_true = -rot.T @ shift / scale
    print(json.dumps({"mode": args.child, "seconds": elapsed, "cpu_seconds": cpu, "peak_rss_mb": peak,
                      "inputs_rss_mb": rss_inputs,
                      "method": res.method, "fitness": res.fitness, "rmse": res.rmse,
                      "rotation_error_deg": angle, "scale_error_pct": abs(res.scale * scale - 1) * 100,
                      "translation_error_m": float(np.linalg.norm(np.array(res.translation) - t_true))}))
    return 0


def run(args: argparse.Namespace) -> int:
    """Run each mode in its own process (clean peak memory) and print the figures."""
    if args.child:
        return _child(args)
    modes = ["anchors", "auto"] if args.mode == "both" else [args.mode]
    print(f"align bench: cloud {args.points:,} points, splat {args.splat_points:,} centres, "
          f"{os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
    for mode in modes:
        cmd = [sys.executable, "-m", "asbuilt.cli.main", "bench", "align", "--child", mode, "--points",
               str(args.points), "--splat-points", str(args.splat_points), "--seed", str(args.seed)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr)
            return proc.returncode
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        print(f"{mode:8s} {r['method']:12s} {r['seconds']:6.2f} s wall ({r['cpu_seconds']:.2f} s CPU)  "
              f"peak RSS {r['peak_rss_mb']:7.0f} MB "
              f"(inputs {r['inputs_rss_mb']:.0f} MB)  fitness {r['fitness']:.3f}  rmse {r['rmse'] * 100:.2f} cm  "
              f"errors: rot {r['rotation_error_deg']:.3f} deg, scale {r['scale_error_pct']:.3f} %, "
              f"trans {r['translation_error_m'] * 100:.2f} cm")
    return 0
