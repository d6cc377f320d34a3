"""Evaluation of segment results against ground truth: per-category TP / FP / FN at point IoU ≥ 0.5 (one-to-one),
precision, recall, and topology accuracy (ground-truth relations found between matched instances)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from asbuilt.core.errors import DataError

COUNTED = ["door", "window", "vent", "light", "urinal", "partition", "basin", "pipe", "valve", "sprinkler"]
STRUCTURE = ["wall", "floor", "ceiling"]
SYMMETRIC = {"connects", "adjacent"}


def load_gt(path: str | Path, n_points: int | None = None) -> dict:
    """Ground truth as {"instance": (N,) int32 per cloud point, "categories": {id: category}, "edges": [...]}.

    Reads gt.json: per-point instance ids as `cloud_instance` (the synth format, docs/formats/gt.md), inline (`point_instance` / `points_instance`) or in a file it
    names (`.npy` or `.ply` with an `instance` property), or per instance as `points` (indices into the cloud);
    instances carry `category` (or `label`); relations in `topology` / `edges` as {a|source, b|target, relation}."""
    path = Path(path)
    try:
        gt = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(path, f"unreadable ground truth ({exc})") from exc
    insts = gt.get("instances")
    if not isinstance(insts, list):
        raise DataError(path, "ground truth has no 'instances' list")
    cats = {}
    for d in insts:
        cat = d.get("category", d.get("label"))
        if "id" not in d or cat is None:
            raise DataError(path, "every ground-truth instance needs 'id' and 'category'")
        cats[int(d["id"])] = str(cat)
    per_point = None
    if "cloud_instance" in gt:
        from asbuilt.synth.gtformat import decode_ids

        per_point = decode_ids(gt["cloud_instance"], where=path).astype(np.int64)
    for key in () if per_point is not None else ("point_instance", "points_instance", "instance"):
        v = gt.get(key)
        if isinstance(v, list):
            per_point = np.asarray(v, np.int64)
            break
        if isinstance(v, str):
            per_point = _per_point_file(path.parent / v)
            break
    if per_point is None and any("points" in d and isinstance(d["points"], list) for d in insts):
        n = n_points if n_points is not None else int(gt.get("n_points", 0))
        if n <= 0:
            n = 1 + max((max(d["points"]) for d in insts if d.get("points")), default=-1)
        per_point = np.full(n, -1, np.int64)
        for d in insts:
            per_point[np.asarray(d.get("points") or [], np.int64)] = int(d["id"])
    if per_point is None:
        raise DataError(path, "ground truth gives no per-point instance ids")
    edges = []
    for e in gt.get("topology", gt.get("edges", [])) or []:
        a, b = e.get("a", e.get("source")), e.get("b", e.get("target"))
        if a is None or b is None or "relation" not in e:
            continue
        edges.append((int(a), int(b), str(e["relation"])))
    return {"instance": per_point, "categories": cats, "edges": edges}


def _per_point_file(p: Path) -> np.ndarray:
    if p.suffix == ".npy":
        return np.load(p).astype(np.int64)
    from plyfile import PlyData

    v = PlyData.read(str(p))["vertex"]
    return np.asarray(v["instance"], np.int64)


def load_results(results_dir: str | Path) -> dict:
    """Predictions from a results folder: per-point instance (labelled.ply), instance labels (segments.json),
    relations (scene_graph.json edges)."""
    d = Path(results_dir)
    from asbuilt.core.scene.writers import read_labelled_ply

    for name in ("labelled.ply", "segments.json"):
        if not (d / name).is_file():
            raise DataError(d / name, "missing from the results folder")
    _, inst, _, _ = read_labelled_ply(d / "labelled.ply")
    seg = json.loads((d / "segments.json").read_text())
    cats = {int(e["id"]): str(e["label"]) for e in seg.get("instances", [])}
    edges = []
    if (d / "scene_graph.json").is_file():
        g = json.loads((d / "scene_graph.json").read_text())
        edges = [(int(e["source"]), int(e["target"]), str(e["relation"])) for e in g.get("edges", [])]
    return {"instance": np.asarray(inst, np.int64), "categories": cats, "edges": edges}


def match(gt_inst: np.ndarray, pred_inst: np.ndarray, gt_cats: dict[int, str], pred_cats: dict[int, str],
          iou_min: float = 0.5) -> tuple[dict[int, int], dict[tuple[int, int], float]]:
    """One-to-one matches gt id → pred id of the same category with point IoU ≥ iou_min (maximum total IoU)."""
    if gt_inst.shape != pred_inst.shape:
        raise DataError("results", f"labelled.ply has {len(pred_inst)} points, the ground truth {len(gt_inst)}")
    g_sizes = {int(k): int(v) for k, v in zip(*np.unique(gt_inst[gt_inst >= 0], return_counts=True))}
    p_sizes = {int(k): int(v) for k, v in zip(*np.unique(pred_inst[pred_inst >= 0], return_counts=True))}
    both = (gt_inst >= 0) & (pred_inst >= 0)
    pairs, counts = np.unique(np.stack([gt_inst[both], pred_inst[both]], axis=1), axis=0, return_counts=True)
    ious: dict[tuple[int, int], float] = {}
    for (g, p), c in zip(pairs.tolist(), counts.tolist()):
        if gt_cats.get(g) is not None and gt_cats.get(g) == pred_cats.get(p):
            ious[(g, p)] = c / (g_sizes[g] + p_sizes[p] - c)
    matches: dict[int, int] = {}
    for cat in set(gt_cats.values()):
        cand = [(g, p, v) for (g, p), v in ious.items() if v >= iou_min and gt_cats[g] == cat]
        if not cand:
            continue
        gs = sorted({g for g, _, _ in cand})
        ps = sorted({p for _, p, _ in cand})
        cost = np.zeros((len(gs), len(ps)))
        for g, p, v in cand:
            cost[gs.index(g), ps.index(p)] = -v
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols):
            if cost[r, c] < 0:
                matches[gs[r]] = ps[c]
    return matches, ious


def evaluate(gt: dict, pred: dict, *, iou_min: float = 0.5) -> dict[str, Any]:
    """The evaluation report: per category tp/fp/fn/precision/recall, totals over COUNTED, topology."""
    g_inst, p_inst = gt["instance"], pred["instance"]
    present_g = set(np.unique(g_inst[g_inst >= 0]).tolist())
    present_p = set(np.unique(p_inst[p_inst >= 0]).tolist())
    g_cats = {k: v for k, v in gt["categories"].items() if k in present_g}
    p_cats = {k: v for k, v in pred["categories"].items() if k in present_p}
    matches, _ = match(g_inst, p_inst, g_cats, p_cats, iou_min)
    rows = {}
    for cat in COUNTED + STRUCTURE:
        n_g = sum(1 for v in g_cats.values() if v == cat)
        n_p = sum(1 for v in p_cats.values() if v == cat)
        tp = sum(1 for g in matches if g_cats[g] == cat)
        rows[cat] = _row(tp, n_p - tp, n_g - tp)
    tot = {k: sum(rows[c][k] for c in COUNTED) for k in ("tp", "fp", "fn")}
    total = _row(tot["tp"], tot["fp"], tot["fn"])
    topo = topology(gt["edges"], pred["edges"], matches, g_cats)
    return {"iou_min": iou_min, "categories": rows, "counted": COUNTED, "structure": STRUCTURE, "total": total,
            "topology": topo, "matches": {str(g): p for g, p in sorted(matches.items())}}


def _row(tp: int, fp: int, fn: int) -> dict:
    return {"tp": tp, "fp": fp, "fn": fn,
            "precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None}


def topology(gt_edges: list[tuple[int, int, str]], pred_edges: list[tuple[int, int, str]], matches: dict[int, int],
             g_cats: dict[int, str]) -> dict:
    """Share of ground-truth relations found as the same relation between the matched predicted instances."""
    pred = set()
    for a, b, r in pred_edges:
        pred.add((a, b, r))
        if r in SYMMETRIC:
            pred.add((b, a, r))
    found, total, by_rel = 0, 0, {}
    for a, b, r in gt_edges:
        if a not in g_cats or b not in g_cats:
            continue
        total += 1
        ok = a in matches and b in matches and (matches[a], matches[b], r) in pred
        found += ok
        s = by_rel.setdefault(r, {"found": 0, "total": 0})
        s["found"] += ok
        s["total"] += 1
    return {"found": found, "total": total, "accuracy": found / total if total else None, "by_relation": by_rel,
            "predicted_edges": len(pred_edges)}


def format_table(report: dict) -> str:
    """A plain-text table of the per-category figures."""
    def f(x):
        return "  -  " if x is None else f"{x:5.2f}"

    lines = [f"{'category':<11}{'TP':>5}{'FP':>5}{'FN':>5}  {'prec.':>5}  {'recall':>6}"]
    for cat in report["counted"]:
        r = report["categories"][cat]
        lines.append(f"{cat:<11}{r['tp']:>5}{r['fp']:>5}{r['fn']:>5}  {f(r['precision'])}  {f(r['recall']):>6}")
    t = report["total"]
    lines.append(f"{'TOTAL':<11}{t['tp']:>5}{t['fp']:>5}{t['fn']:>5}  {f(t['precision'])}  {f(t['recall']):>6}")
    lines.append("structure (not counted):")
    for cat in report["structure"]:
        r = report["categories"][cat]
        lines.append(f"{cat:<11}{r['tp']:>5}{r['fp']:>5}{r['fn']:>5}  {f(r['precision'])}  {f(r['recall']):>6}")
    topo = report["topology"]
    acc = "n/a" if topo["accuracy"] is None else f"{topo['accuracy']:.2f}"
    lines.append(f"topology: {topo['found']}/{topo['total']} ground-truth relations found (accuracy {acc}), "
                 f"{topo['predicted_edges']} predicted")
    return "\n".join(lines)
