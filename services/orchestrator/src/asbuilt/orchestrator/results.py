"""Results of a segment job in out_dir: labelled.ply, segments.json, scene_graph.json, trace.json, alignment.json,
report.html and one snapshot PNG per flagged instance (flag_NNNN.png)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .lifting import project_points
from .state import atomic_write_bytes, atomic_write_json

if TYPE_CHECKING:
    from .loop import SegmentJob

RESULT_FILES = ["labelled.ply", "segments.json", "scene_graph.json", "trace.json", "alignment.json", "report.html"]


def off_pipe_valves(imap, xyz: np.ndarray, reach_m: float) -> dict[int, str]:
    """Valve instances that the scan geometry contradicts: a valve sits on a pipe, so one with no pipe instance's
    point within reach_m (metres) of its points is not reported as a valve. xyz (N, 3) metres; {id: reason}."""
    from scipy.spatial import cKDTree

    pipe = np.isin(imap.owner, [i for i, inst in imap.instances.items() if inst.label == "pipe"])
    tree = cKDTree(xyz[pipe]) if pipe.any() else None
    out = {}
    for inst in imap.instances.values():
        idx = imap.points_of(inst.id)
        if inst.label != "valve" or not len(idx):
            continue
        gap = float(tree.query(xyz[idx], k=1)[0].min()) if tree is not None else np.inf
        if gap > reach_m:
            out[inst.id] = (f"'valve' but no pipe within {reach_m:.2f} m (nearest {gap:.2f} m): a valve sits on a pipe"
                            if np.isfinite(gap) else "'valve' but no pipe was found: a valve sits on a pipe")
    return out


def floating_pipes(imap, xyz: np.ndarray, floor_z: float, ceiling_z: float, *, floor_m: float = 0.3,
                   ceiling_m: float = 0.5, end_m: float = 0.05, reach_m: float = 0.1, min_points: int = 5,
                   plumb: float = 0.9) -> dict[int, str]:
    """Pipe instances that the scan geometry contradicts: a plumb 'pipe' (axis within about 25 degrees of vertical)
    whose lowest point stands floor_m over the floor and highest ceiling_m under the ceiling (heights floor_z,
    ceiling_z), with no point of the plumbing (another pipe but such a bar, a valve, a sprinkler, a basin or a
    urinal) within reach_m of its last end_m at either end, ends in the air at both ends and connects nothing (a
    screen seen as scan lines side by side). xyz (N, 3) metres, z up; {id: reason}."""
    from scipy.spatial import cKDTree

    from .lifting import fit_axis

    bars = {}
    for inst in imap.instances.values():
        idx = imap.points_of(inst.id)
        if inst.label != "pipe" or len(idx) < min_points:
            continue
        z = xyz[idx, 2]
        if z.min() - floor_z >= floor_m and ceiling_z - z.max() >= ceiling_m and abs(
                float(fit_axis(xyz[idx])[1][2])) >= plumb:
            bars[inst.id] = (idx[(z <= z.min() + end_m) | (z >= z.max() - end_m)], float(z.min()), float(z.max()))
    others = np.nonzero(np.isin(imap.owner, [i for i, inst in imap.instances.items() if i not in bars and inst.label
                                             in ("pipe", "valve", "sprinkler", "basin", "urinal")]))[0]
    tree = cKDTree(xyz[others]) if len(others) else None
    out = {}
    for i, (ends, lo, hi) in bars.items():
        if tree is not None and any(tree.query_ball_point(xyz[ends], reach_m, return_length=True)):
            continue
        out[i] = (f"plumb 'pipe' from {lo - floor_z:.2f} m to {hi - floor_z:.2f} m up, both ends in the air and "
                  "joined to nothing: a pipe connects something")
    return out


def too_small_to_report(n_points: int, L) -> bool:
    """True when an instance holds fewer scan points than even a device needs (min_device_points): a sliver a
    re-cut in the last round left, too small to be named."""
    return n_points < L.min_device_points


def too_weak_to_report(inst, L) -> bool:
    """True when an instance's label is too weak to report as a detection: its probability is under
    report_min_probability, or probability x mask score is under report_min_confidence while the probability
    is under label_prob_min (a label given with confidence stands even on a poor mask, which stays flagged)."""
    confidence = inst.probability * min(1.0, inst.best_score)
    return inst.probability < L.report_min_probability or (confidence < L.report_min_confidence
                                                           and inst.probability < L.label_prob_min)


def _flag_reasons(job: "SegmentJob", inst, reason: dict, implausible: dict[int, str] | None = None) -> list[str]:
    L = job.loop
    out = [implausible[inst.id]] if implausible and inst.id in implausible else []
    if not inst.confident(L.mask_score_min, L.label_prob_min):
        out.append(f"{inst.label!r} stays ambiguous after {job.doc['targets'].get(f'instance:{inst.id}', {}).get('ops', 0)} operations: "
                   f"best mask score {inst.best_score:.2f} (min {L.mask_score_min}), label probability "
                   f"{inst.probability:.2f} (min {L.label_prob_min})")
    for end in (reason or {}).get("ends", []):
        if end["instance_id"] == inst.id and end["status"] in ("pending", "unexplained"):
            out.append(f"end {end['end']} at {np.round(end['point'], 2).tolist()} is dangling ({end['status']}"
                       + (f": {end['explanation']}" if end.get("explanation") else "") + ")")
    return out


def _hypothesis(inst_id: int, reason: dict, fallback: list[str]) -> str:
    hyps = [h for h in (reason or {}).get("hypotheses", []) if h["instance_id"] == inst_id and h["status"] != "rejected"]
    if hyps:
        return "; ".join(h["text"] for h in hyps)
    return "; ".join(fallback)


def _best_camera(job: "SegmentJob", inst, point: np.ndarray | None) -> dict:
    """The cloud-frame camera of the last operation on the instance, else its best view."""
    views = {v["id"]: v for v in job.doc["views"]}
    key = f"instance:{inst.id}"
    hist = job.doc["targets"].get(key, {}).get("history", [])
    done = [h["view"] for h in hist if h["view"] in views]
    for ek in job.doc["targets"]:
        if ek.startswith(f"end:{inst.id}:"):
            done += [h["view"] for h in job.doc["targets"][ek].get("history", []) if h["view"] in views]
    vid = done[-1] if done else max(inst.evidence, key=lambda e: e.score * e.probability).view
    cam = views[vid]["camera_cloud"]
    return {"view": vid, "K": cam["K"], "world_to_camera": cam["world_to_camera"], "width": cam["width"],
            "height": cam["height"]}


def write_results(job: "SegmentJob") -> list[str]:
    """Write every result file into the job's out_dir atomically; returns the file names written."""
    from asbuilt.core.scene import write_labelled_ply

    from . import overlay
    from .report import write_report

    out = Path(job.doc["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    imap = job.imap
    assert imap is not None
    L = job.loop
    vocab = list(job.inputs.vocabulary)
    reason = job.doc.get("reason") or {}
    site = job.doc.get("site") or {}
    implausible = off_pipe_valves(imap, job.scene.xyz, L.valve_pipe_m)
    if "floor_z" in site and "ceiling_z" in site:
        implausible.update(floating_pipes(imap, job.scene.xyz, site["floor_z"], site["ceiling_z"]))
    final_label = {}
    counts = np.bincount(imap.owner[imap.owner >= 0], minlength=imap.next_id)
    columns = {int(k) for k in job.doc.get("columns", {})}
    for inst in imap.instances.values():
        weak = too_weak_to_report(inst, L) and _flag_reasons(job, inst, reason)
        small = too_small_to_report(int(counts[inst.id]), L) and inst.id not in columns
        final_label[inst.id] = "unknown" if weak or small or inst.id in implausible else inst.label
    labels = list(vocab)
    if "unknown" in final_label.values():
        labels.append("unknown")
    n = len(job.scene.xyz)
    instance = np.full(n, -1, np.int32)
    label = np.full(n, -1, np.int32)
    entries = []
    files = list(RESULT_FILES)
    for inst in sorted(imap.instances.values(), key=lambda i: i.id):
        idx = imap.points_of(inst.id)
        if len(idx) == 0:
            continue
        instance[idx] = inst.id
        label[idx] = labels.index(final_label[inst.id])
        pts = job.scene.xyz[idx]
        flags = _flag_reasons(job, inst, reason, implausible)
        if too_small_to_report(len(idx), L) and inst.id not in columns:
            flags.append(f"only {len(idx)} scan points (fewer than {L.min_device_points}): not named")
        entry = {
            "id": int(inst.id), "label": final_label[inst.id], "best_label": inst.label,
            "confidence": round(float(inst.probability * min(1.0, inst.best_score)), 4),
            "label_probability": round(float(inst.probability), 4), "mask_score": round(float(inst.best_score), 4),
            "status": "flagged" if flags else "verified", "points": int(len(idx)),
            "aabb": {"min": pts.min(axis=0).tolist(), "max": pts.max(axis=0).tolist()},
            "centroid": pts.mean(axis=0).tolist(), "views": inst.views,
            "evidence": [e.to_dict() for e in inst.evidence],
        }
        if flags:
            cam = _best_camera(job, inst, None)
            entry["hypothesis"] = _hypothesis(inst.id, reason, flags)
            entry["flags"] = flags
            entry["camera"] = {k: cam[k] for k in ("K", "world_to_camera", "width", "height")}
            view = next(v for v in job.doc["views"] if v["id"] == cam["view"])
            rgb = overlay.read_png(job.ckpt.dir / view["rgb"])
            snap = _snapshot(rgb, view, pts)
            name = f"flag_{inst.id:04d}.png"
            atomic_write_bytes(out / name, overlay.png_bytes(snap))
            entry["snapshot"] = name
            files.append(name)
        entries.append(entry)

    write_labelled_ply(out / "labelled.ply", job.scene.cloud, instance, label, labels)
    stop = job.doc.get("stop") or {}
    atomic_write_json(out / "segments.json", {
        "job_id": job.doc["job_id"], "labels": labels, "instances": entries,
        "stop": stop, "coverage": stop.get("coverage"), "block": job.doc["block"],
    })
    graph = reason.get("graph", {"nodes": [], "edges": []})
    atomic_write_json(out / "scene_graph.json", {
        "nodes": graph.get("nodes", []), "edges": graph.get("edges", []), "ends": reason.get("ends", []),
        "hypotheses": reason.get("hypotheses", []), "consistent": reason.get("consistent"),
        "frame": "cloud",
    })
    atomic_write_json(out / "trace.json", {
        "job_id": job.doc["job_id"], "stop": stop, "rounds": job.doc["round"], "views": len(job.doc["views"]),
        "timings_s": job.doc.get("timings", {}), "questions": job.doc.get("asked", {}),
        "targets": job.doc.get("targets", {}), "steps": job.doc["trace"], "written": time.time(),
    })
    atomic_write_json(out / "alignment.json", {**job.doc["alignment"], "direction": "x_cloud = scale * R @ x_splat + t"})
    write_report(job, entries, labels, out / "report.html")
    return files


def _snapshot(rgb: np.ndarray, view: dict, pts: np.ndarray) -> np.ndarray:
    """The view's image with the flagged instance's scan points drawn in red."""
    import cv2

    from asbuilt.core.messages import Camera

    cam = Camera(**view["camera_cloud"])
    uv, z = project_points(cam.K_array, cam.world_to_camera_array, pts)
    ok = np.isfinite(z) & (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    img = rgb.copy()
    for u, v in uv[ok][:: max(1, ok.sum() // 3000)]:
        cv2.circle(img, (int(u), int(v)), 1, (255, 0, 0), -1)
    return img

