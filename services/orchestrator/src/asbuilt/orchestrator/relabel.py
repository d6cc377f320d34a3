"""How the loop asks the VLM again: instances drawn as numbered masks on the view that saw them best, and point
groups tried as objects of their own (kept only when named with confidence)."""

from __future__ import annotations

import time

import numpy as np

from asbuilt.core import cameras
from asbuilt.core.messages import Camera, LabelMasksTask

from . import overlay
from .lifting import Evidence, pipe_axis, touches_border
from .overlay import mask_bbox
from .state import atomic_write_bytes


class Relabelling:
    """The relabelling of a `SegmentJob` (it provides doc, loop, imap, scene, ckpt, inputs, ports, trace, _timed and
    _features)."""

    def _best_view(self, pts: np.ndarray) -> int | None:
        """The view whose frame holds most of scan points `pts` (K,), nearest first on ties; None when none does."""
        best, key = None, None
        for view in self.doc["views"]:
            cam = Camera(**view["camera_cloud"])
            ok = cameras.in_frustum(cam, self.scene.xyz[pts])
            if ok.sum() >= 3:
                z = cameras.project(cam, self.scene.xyz[pts][ok])[1]
                if key is None or (int(ok.sum()), -float(np.median(z))) > key:
                    best, key = view["id"], (int(ok.sum()), -float(np.median(z)))
        return best

    def _relabel(self, inst_ids: list[int], why: str, scores: dict[int, float] | None = None,
                 extra_pipes: list[dict] | None = None) -> list[dict]:
        """Ask the VLM to label instances again, each drawn as a numbered mask (its scan points projected) on the
        view that saw most of it (for an instance without observations, the view whose frame holds most of it,
        its mask score taken from `scores`), its features measured against the known pipes and `extra_pipes`
        (axis segments); the answers join their evidence and are returned as {instance, label, probability}."""
        import cv2

        assert self.imap is not None
        seen = {v["id"] for v in self.doc["views"]}
        by_view: dict[int, list[int]] = {}
        for i in inst_ids:
            ev = [e for e in self.imap.instances[i].evidence if e.view in seen]
            vid = max(ev, key=lambda e: e.n_points).view if ev else self._best_view(self.imap.points_of(i))
            if vid is not None:
                by_view.setdefault(vid, []).append(i)
        got: list[dict] = []
        pipes = self._known_pipes() + list(extra_pipes or [])
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
        for vid, ids in sorted(by_view.items()):
            view = next(v for v in self.doc["views"] if v["id"] == vid)
            cam = Camera(**view["camera_cloud"])
            masks, kept, features = [], [], {}
            for i in ids:
                pts = self.imap.points_of(i)
                ok = cameras.in_frustum(cam, self.scene.xyz[pts])
                if ok.sum() < 3:
                    continue
                uv = cameras.project(cam, self.scene.xyz[pts][ok])[0]
                m = np.zeros((cam.height, cam.width), np.uint8)
                m[uv[:, 1].astype(int), uv[:, 0].astype(int)] = 1
                m = cv2.dilate(m, disk).astype(bool)
                masks.append(m)
                kept.append(i)
                features[len(kept)] = self._features(pts, pipes, int(m.sum()), list(mask_bbox(m)))
            if not kept:
                continue
            rgb = overlay.read_png(self.ckpt.dir / view["rgb"])
            marked = overlay.draw_marks(rgb, np.stack(masks), list(range(1, len(kept) + 1)))
            image = f"views/{vid:03d}_relabel_r{self.doc['round']}.png"
            atomic_write_bytes(self.ckpt.asset(image), overlay.png_bytes(marked))
            task = LabelMasksTask(image=marked, mask_ids=list(range(1, len(kept) + 1)),
                                  vocabulary=list(self.inputs.vocabulary), features=features)
            t0 = time.perf_counter()
            ans = self.ports.label(task, self.loop.vlm_deadline_s)
            self._timed("label", t0)
            vocab = set(self.inputs.vocabulary)
            for ml in ans.labels:
                if 1 <= ml.mask_id <= len(kept):
                    inst = self.imap.instances[kept[ml.mask_id - 1]]
                    lab = ml.label if ml.label in vocab else "unknown"
                    m = masks[ml.mask_id - 1]
                    score = max((e.score for e in inst.evidence), default=(scores or {}).get(inst.id, 0.0))
                    rec = {"mask": len(view["masks"]), "score": score,
                           "pixels": int(m.sum()), "n_points": int(len(self.imap.points_of(inst.id))),
                           "bbox": list(mask_bbox(m)), "touches_border": touches_border(m), "label": lab,
                           "probability": float(ml.probability), "instance": inst.id,
                           "decision": "projected instance labelled again"}
                    view["masks"].append(rec)
                    inst.add_evidence([Evidence(view=vid, mask=rec["mask"], score=rec["score"], label=lab,
                                                probability=rec["probability"], n_points=rec["n_points"],
                                                truncated=rec["touches_border"])])
                    got.append({"instance": inst.id, "label": lab, "probability": ml.probability, "view": vid,
                                "mask": rec["mask"]})
            self.trace("relabel", f"view {vid}: asked {ans.model} to label {len(kept)} instances again ({why})",
                       view=vid, model=ans.model, labels=[g for g in got if g["instance"] in kept], image=image)
        return got

    def _candidates(self, groups: list[np.ndarray], why: str, refused: set[str],
                    extra_pipes: list[dict] | None = None,
                    min_prob: float | None = None) -> tuple[list[int], list[int]]:
        """Try point groups (index arrays) as objects of their own: each becomes an instance, labelled on the view
        that frames it best (with `extra_pipes` among the known pipes), and is kept only when the VLM names it
        with a label outside `refused` and a probability of at least min_prob (default label_prob_min); the
        others give their points back. A point in two groups goes to the first (so each gives back only its own);
        a group left empty is not tried. Returns (tried, kept) ids."""
        from .lifting import Instance

        assert self.imap is not None
        before: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        scores: dict[int, float] = {}
        claimed = np.zeros(len(self.imap.owner), bool)
        for idx in groups:
            idx = idx[~claimed[idx]]
            if not len(idx):
                continue
            claimed[idx] = True
            src = self.imap.owner[idx]
            new = self.imap.next_id
            self.imap.next_id += 1
            self.imap.instances[new] = Instance(new)
            before[new] = (idx, src.copy(), self.imap.strength[idx].copy())
            if (src >= 0).any():
                scores[new] = self.imap.instances[int(np.bincount(src[src >= 0]).argmax())].best_score
            self.imap.owner[idx] = new
        if not before:
            return [], []
        got = {g["instance"]: g for g in self._relabel(list(before), why, scores, extra_pipes)}
        kept = []
        floor = self.loop.label_prob_min if min_prob is None else min_prob
        for new, (idx, owner, strength) in before.items():
            g = got.get(new)
            if g and g["label"] not in refused | {"unknown"} and g["probability"] >= floor:
                kept.append(new)
                continue
            self.imap.owner[idx], self.imap.strength[idx] = owner, strength
            del self.imap.instances[new]
        return list(before), kept

    def _relabel_record(self, inst_id: int) -> tuple[int, dict] | None:
        """(view id, mask record) of the last time `_relabel` drew instance inst_id on a view; None if never."""
        for view in reversed(self.doc["views"]):
            for rec in reversed(view["masks"]):
                if rec.get("instance") == inst_id:
                    return view["id"], rec
        return None

    def _known_pipes(self) -> list[dict]:
        """Axis segments {start, end, radius} (cloud frame, metres) of the pipe instances found so far, down to the
        short drops a head hangs from (min_device_points)."""
        if self.imap is None:
            return []
        out = []
        for inst in self.imap.instances.values():
            if inst.label != "pipe":
                continue
            idx = self.imap.points_of(inst.id)
            if len(idx) < self.loop.min_device_points:
                continue
            c, d, t0, t1, radius = pipe_axis(self.scene.xyz[idx])
            out.append({"start": (c + t0 * d).tolist(), "end": (c + t1 * d).tolist(), "radius": radius})
        return out

