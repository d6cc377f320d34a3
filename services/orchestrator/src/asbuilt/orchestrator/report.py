"""report.html: one self-contained page (images embedded as data URIs) a person can read to follow every decision."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import TYPE_CHECKING

from .state import atomic_write_bytes

if TYPE_CHECKING:
    from .loop import SegmentJob

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;max-width:1200px;color:#222}
h1{font-size:1.5em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.9em} td,th{border:1px solid #ddd;padding:.25em .5em;text-align:left;vertical-align:top}
.views{display:flex;flex-wrap:wrap;gap:1em} .view{border:1px solid #ddd;padding:.5em;width:360px;font-size:.85em}
.view img{width:100%} .flag{background:#fff4e5} .ok{color:#2a7a2a} .bad{color:#b03030}
.step{font-family:ui-monospace,monospace;font-size:.8em;white-space:pre-wrap} .muted{color:#777}
"""


def _img(path: Path) -> str:
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'


def _e(x: object) -> str:
    return html.escape(str(x))


def write_report(job: "SegmentJob", entries: list[dict], labels: list[str], path: Path) -> None:
    """Write report.html for a finished job from its document, instance entries and result images."""
    doc = job.doc
    state_dir = job.ckpt.dir
    out_dir = Path(doc["out_dir"])
    stop = doc.get("stop") or {}
    reason = doc.get("reason") or {}
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>asbuilt report {_e(doc['job_id'])}</title>"
             f"<style>{_CSS}</style></head><body>"]
    parts.append(f"<h1>Segmentation report — job {_e(doc['job_id'])}</h1>")
    a = doc.get("alignment") or {}
    parts.append("<p>"
                 f"Stop reason: <b>{_e(stop.get('reason', 'n/a'))}</b><br>"
                 f"Rounds: {doc['round']} · views rendered: {len(doc['views'])} · instances: {len(entries)} · "
                 f"flagged: {sum(1 for e in entries if e['status'] == 'flagged')} · "
                 f"coverage: {stop.get('coverage', 0):.3f} (threshold {job.loop.coverage_threshold})<br>"
                 f"Alignment: {_e(a.get('method'))}, scale {a.get('scale', 0):.4f}, RMSE {a.get('rmse', 0):.4f} m, "
                 f"fitness {a.get('fitness', 0):.3f}</p>")

    parts.append("<h2>Instances</h2><table><tr><th>id</th><th>label</th><th>status</th><th>confidence</th>"
                 "<th>mask score</th><th>label prob.</th><th>points</th><th>views</th></tr>")
    for e in entries:
        cls = " class='flag'" if e["status"] == "flagged" else ""
        parts.append(f"<tr{cls}><td>{e['id']}</td><td>{_e(e['label'])}</td><td>{_e(e['status'])}</td>"
                     f"<td>{e['confidence']:.2f}</td><td>{e['mask_score']:.2f}</td><td>{e['label_probability']:.2f}</td>"
                     f"<td>{e['points']}</td><td>{_e(e['views'])}</td></tr>")
    parts.append("</table>")

    flagged = [e for e in entries if e["status"] == "flagged"]
    parts.append(f"<h2>Flagged for review ({len(flagged)})</h2>")
    if not flagged:
        parts.append("<p class='ok'>Nothing left for human review.</p>")
    for e in flagged:
        parts.append(f"<div class='view flag'><b>instance {e['id']} ({_e(e['label'])})</b><br>{_e(e['hypothesis'])}<br>"
                     f"{_img(out_dir / e['snapshot'])}</div>")

    parts.append("<h2>Scene graph</h2>")
    graph = reason.get("graph") or {}
    edges = graph.get("edges", [])
    if edges:
        parts.append("<table><tr><th>source</th><th>relation</th><th>target</th><th>evidence</th></tr>")
        for ed in edges:
            parts.append(f"<tr><td>{ed['source']}</td><td>{_e(ed['relation'])}</td><td>{ed['target']}</td>"
                         f"<td class='step'>{_e(json.dumps(ed.get('evidence', {}))[:300])}</td></tr>")
        parts.append("</table>")
    else:
        parts.append("<p class='muted'>No relations.</p>")
    ends = reason.get("ends", [])
    if ends:
        parts.append("<h3>Pipe ends</h3><table><tr><th>pipe</th><th>end</th><th>point</th><th>status</th><th>explanation</th></tr>")
        for en in ends:
            cls = "bad" if en["status"] in ("pending", "unexplained") else "ok"
            parts.append(f"<tr><td>{en['instance_id']}</td><td>{en['end']}</td><td>{_e([round(v, 2) for v in en['point']])}</td>"
                         f"<td class='{cls}'>{_e(en['status'])}</td><td>{_e(en.get('explanation', ''))}</td></tr>")
        parts.append("</table>")

    parts.append("<h2>Views</h2><div class='views'>")
    for v in doc["views"]:
        img = _img(state_dir / v["labels_image"]) if v.get("labels_image") else _img(state_dir / v["rgb"])
        kept = [m for m in v["masks"] if "instance" in m]
        rows = "".join(f"<tr><td>{m['mask']}</td><td>{_e(m['label'])}</td><td>{m['probability']:.2f}</td>"
                       f"<td>{m['score']:.2f}</td><td>{m['instance']}</td><td>{_e(m['decision'])}</td></tr>" for m in kept)
        parts.append(f"<div class='view'><b>view {v['id']}</b> · {_e(v['kind'])}"
                     + (f" · target {_e(v['target_key'])}" if v.get("target_key") else "")
                     + f"<br><span class='muted'>{_e(v['reason'])}</span><br>{img}"
                     f"<table><tr><th>mask</th><th>label</th><th>prob.</th><th>score</th><th>inst.</th><th>decision</th></tr>"
                     f"{rows}</table></div>")
    parts.append("</div>")

    parts.append("<h2>Checks, questions, geometric re-cuts and operations</h2>"
                 "<table><tr><th>#</th><th>step</th><th>decision</th><th>image</th></tr>")
    by_view = {v["id"]: v for v in doc["views"]}
    for t in doc["trace"]:
        if t["step"] not in ("check", "verify", "hypothesis", "operation", "n_max", "stop_check", "stop",
                             "operation_skipped", "align", "plan", "resume", "pipe_runs", "fixtures", "plates",
                             "surfaces", "drop_ends", "relabel", "merge_fragments", "assemble", "split_pipes",
                             "settle"):
            continue
        img = ""
        d = t.get("data", {})
        vid = d.get("view")
        if t["step"] == "relabel" and d.get("image"):
            img = _img(state_dir / d["image"])
        elif t["step"] == "verify" and vid in by_view:
            img = _img(state_dir / by_view[vid]["rgb"])
        if t["step"] == "operation":
            vlist = [v for v in doc["views"] if v.get("target_key") == d.get("target_key")]
            opv = next((v for v in vlist if (v.get("operation") or {}).get("id") == (d.get("operation") or {}).get("id")), None)
            if opv is not None:
                img = _img(state_dir / (opv.get("labels_image") or opv["rgb"]))
        img = img.replace("<img ", "<img style='width:240px' ") if img else ""
        parts.append(f"<tr><td>{t['seq']}</td><td>{_e(t['step'])}</td><td class='step'>{_e(t['message'])}</td><td>{img}</td></tr>")
    parts.append("</table>")
    parts.append(f"<p class='muted'>Labels: {_e(', '.join(labels))}. Frames: results in the cloud frame (metres).</p>")
    parts.append("</body></html>")
    atomic_write_bytes(path, "\n".join(parts).encode())
