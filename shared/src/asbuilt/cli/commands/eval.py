"""`asbuilt eval --gt gt.json --results DIR`: per-category TP/FP/FN, precision, recall and topology accuracy."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `asbuilt eval`."""
    parser.add_argument("--gt", required=True, help="ground truth gt.json (from `asbuilt synth`)")
    parser.add_argument("--results", required=True, help="results folder of a segment job (labelled.ply, segments.json)")
    parser.add_argument("--iou", type=float, default=0.5, help="point IoU for a match (default 0.5)")
    parser.add_argument("--out", default=None, help="where to write eval.json (default RESULTS/eval.json)")


def run(args: argparse.Namespace) -> int:
    """Evaluate, print the table, write eval.json."""
    from asbuilt.orchestrator.evaluate import evaluate, format_table, load_gt, load_results
    from asbuilt.orchestrator.state import atomic_write_json

    pred = load_results(args.results)
    gt = load_gt(args.gt, n_points=len(pred["instance"]))
    report = evaluate(gt, pred, iou_min=args.iou)
    out = Path(args.out) if args.out else Path(args.results) / "eval.json"
    atomic_write_json(out, report)
    print(format_table(report))
    sys.stderr.write(f"wrote {out}\n")
    return 0
