"""The `segment` process: the active perception loop as a resumable state machine, one checkpoint per step.

Phases: align → plan (initial looks) → views (render, segment, label, lift, merge; one view per step) →
reason (scene graph, checks, VLM verification, stop criteria, operations → more views) → finalize (results).
Cameras live in the splat (render) frame; scan points, instances, the scene graph and every result are in
the cloud frame; `Similarity` maps between them."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from asbuilt.core import cameras
from asbuilt.core.errors import AsbuiltError, Cancelled, DataError, InputError
from asbuilt.core.logging import get_logger
from asbuilt.core.messages import AnchorPair, Camera, LabelMasksTask, SceneRef, VerifyTask
from asbuilt.core.messages.reasoner import InstanceInput, InstanceView, ReasonRequest, ReasonResult, SiteContext

from . import overlay
from .lifting import (Evidence, InstanceMap, Similarity, assign_mask_points, join_sanitary_pieces,
                      merge_compact_fragments, merge_coplanar_fragments, pipe_axis, split_pipes_at_junctions,
                      touches_border, visible_pixels)
from .operations import OperationPlanning, camera_dict, camera_from
from .ports import Ports
from .settings import DEVICES, LoopSettings, SegmentInputs, parse_inputs
from .state import Checkpoint, atomic_write_bytes

log = get_logger(__name__)

EmitFn = Callable[[dict], None]
PHASES = ("align", "plan", "views", "reason", "finalize", "done")


class SceneCache:
    """The scan of a job in memory: cloud-frame xyz (N, 3), colours, and its splat-frame copy."""

    def __init__(self, cloud_path: str = "", *, cloud=None) -> None:
        if cloud is None:
            from asbuilt.core.scene import read_cloud

            cloud = read_cloud(cloud_path)
        self.cloud = cloud
        if len(self.cloud) == 0:
            raise DataError(cloud_path or "cloud", "the point cloud has no points")
        self.xyz = self.cloud.xyz
        self.rgb = self.cloud.rgb if self.cloud.rgb is not None else np.full((len(self.cloud), 3), 128, np.uint8)
        self._splat_xyz: np.ndarray | None = None
        self._sim: Similarity | None = None

    def splat_xyz(self, sim: Similarity) -> np.ndarray:
        """The scan's points in the splat frame (N, 3)."""
        if self._splat_xyz is None or self._sim is not sim:
            self._splat_xyz = sim.to_splat(self.xyz)
            self._sim = sim
        return self._splat_xyz


def mask_bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) pixel box of a (H, W) mask, x1/y1 exclusive."""
    ys, xs = np.nonzero(mask)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


class SegmentJob(OperationPlanning):
    """One `segment` job: `run()` steps the state machine until done, checkpointing after every step."""

    def __init__(self, doc: dict, arrays: dict[str, np.ndarray] | None, ports: Ports, *, emit: EmitFn,
                 cancel: threading.Event | None = None, shutdown: threading.Event | None = None,
                 scene_cache: SceneCache | None = None) -> None:
        self.doc = doc
        self.ports = ports
        self.emit_fn = emit
        self.cancel = cancel or threading.Event()
        self.shutdown = shutdown or threading.Event()
        self.ckpt = Checkpoint(doc["out_dir"])
        self.inputs: SegmentInputs = parse_inputs(doc["inputs"], LoopSettings(**doc.get("loop_defaults", {})))
        self.loop: LoopSettings = self.inputs.loop
        self.scene_ref = SceneRef(**doc["scene"])
        self._scene = scene_cache
        self._occupancy = None
        self._hidden: list[np.ndarray] = []
        self.imap: InstanceMap | None = None
        if arrays is not None and "owner" in arrays:
            self.imap = InstanceMap.from_state(doc["instances"], arrays)
        self.timings: dict[str, float] = doc.setdefault("timings", {})
        self._seq_path = self.ckpt.dir / "seq"
        try:
            doc["seq"] = max(int(doc.get("seq", 0)), int(self._seq_path.read_text()))
        except (OSError, ValueError):
            pass

    # ---- construction -------------------------------------------------------------------------------
    @staticmethod
    def new_doc(job_id: str, process: str, inputs: dict, scene: SceneRef, out_dir: str,
                loop_defaults: LoopSettings) -> dict:
        """A fresh job document (validates the inputs first)."""
        parse_inputs(inputs, loop_defaults)
        now = time.time()
        return {
            "job_id": job_id, "process": process, "inputs": inputs, "scene": scene.model_dump(),
            "out_dir": str(out_dir), "loop_defaults": loop_defaults.model_dump(),
            "status": "accepted", "progress": 0.0, "message": "accepted", "phase": "align", "seq": 0,
            "created": now, "started": None, "finished": None, "updated": now,
            "alignment": None, "block": None, "site": {}, "pending": [], "views": [], "targets": {},
            "round": 0, "verified": {}, "asked": {}, "reason": None, "stop": None, "trace": [],
            "instances": {"next_id": 0, "instances": []}, "results": [], "timings": {}, "n_points": 0,
        }

    # ---- helpers ------------------------------------------------------------------------------------
    @property
    def scene(self) -> SceneCache:
        if self._scene is None:
            self._scene = SceneCache(self.scene_ref.cloud_path)
        return self._scene

    @property
    def sim(self) -> Similarity:
        a = self.doc["alignment"]
        if not hasattr(self, "_sim") or self._sim_src is not a:
            self._sim = Similarity.from_dict(a)
            self._sim_src = a
        return self._sim

    def emit(self, kind: str, message: str, data: dict | None = None) -> None:
        """Record, log (for a gateway that missed it) and publish one event; trace events also go into the job's
        trace."""
        self.doc["seq"] += 1
        atomic_write_bytes(self._seq_path, str(self.doc["seq"]).encode())
        ev = {"job_id": self.doc["job_id"], "seq": self.doc["seq"], "kind": kind, "progress": self.doc["progress"],
              "status": self.doc["status"], "message": message, "data": data or {}, "ts": time.time()}
        if kind == "trace":
            self.doc["trace"].append({"seq": ev["seq"], "ts": ev["ts"], "step": (data or {}).get("step", ""),
                                      "message": message, "data": data or {}})
        self.ckpt.log_event(ev)
        self.emit_fn(ev)

    def trace(self, step: str, message: str, **data: Any) -> None:
        self.emit("trace", message, {"step": step, **_plain(data)})

    def progress(self, value: float, message: str) -> None:
        self.doc["progress"] = float(max(self.doc["progress"], min(100.0, value)))
        self.doc["message"] = message
        self.emit("progress", message)

    def checkpoint(self) -> None:
        self.doc["updated"] = time.time()
        if self.imap is not None:
            meta, arrays = self.imap.state()
            self.doc["instances"] = meta
        else:
            arrays = {}
        self.ckpt.save(self.doc, arrays)

    def _timed(self, stage: str, t0: float) -> None:
        self.timings[stage] = self.timings.get(stage, 0.0) + (time.perf_counter() - t0)

    # ---- the machine ---------------------------------------------------------------------------------
    def run(self) -> dict:
        """Step until done, failed or cancelled; returns the final job document."""
        if self.doc["status"] in ("successful", "failed", "dismissed"):
            return self.doc
        resumed = self.doc["started"] is not None
        self.doc["status"] = "running"
        self.doc["started"] = self.doc["started"] or time.time()
        self.emit("status", "resumed from checkpoint" if resumed else "started",
                  {"phase": self.doc["phase"], "resumed": resumed})
        if resumed:
            self.trace("resume", f"resumed in phase {self.doc['phase']} after {len(self.doc['views'])} views",
                       phase=self.doc["phase"], views=len(self.doc["views"]), pending=len(self.doc["pending"]))
        try:
            while self.doc["phase"] != "done":
                if self.shutdown.is_set():
                    log.info("job %s paused for shutdown in phase %s", self.doc["job_id"], self.doc["phase"])
                    return self.doc
                if self.cancel.is_set():
                    raise Cancelled(f"job {self.doc['job_id']} cancelled")
                getattr(self, "_step_" + self.doc["phase"])()
                self.checkpoint()
        except Cancelled as exc:
            self._end("dismissed", exc.message)
        except AsbuiltError as exc:
            log.warning("job %s failed: %s", self.doc["job_id"], exc.message)
            self._end("failed", f"{exc.code}: {exc.message}")
        except Exception as exc:  # a bug: fail the job with the reason, keep the service alive
            log.exception("job %s crashed", self.doc["job_id"])
            self._end("failed", f"internal: {type(exc).__name__}: {exc}")
        return self.doc

    def _end(self, status: str, message: str) -> None:
        self.doc["status"] = status
        self.doc["message"] = message
        self.doc["finished"] = time.time()
        self.emit("status", message, {"status": status})
        self.checkpoint()

    # ---- align ---------------------------------------------------------------------------------------
    def _step_align(self) -> None:
        t0 = time.perf_counter()
        anchors = self._anchors()
        res = self.ports.align(self.scene_ref, anchors)
        self._timed("align", t0)
        self.doc["alignment"] = {
            "scale": res.scale, "rotation": [list(r) for r in res.rotation], "translation": list(res.translation),
            "matrix": [list(r) for r in res.matrix], "rmse": res.rmse, "fitness": res.fitness, "method": res.method,
            "anchors": len(anchors),
        }
        self.trace("align", f"aligned splat to cloud by {res.method}: scale {res.scale:.4f}, RMSE {res.rmse:.4f} m, "
                   f"fitness {res.fitness:.3f}", alignment=self.doc["alignment"])
        self.doc["phase"] = "plan"
        self.progress(5, "aligned")

    def _anchors(self) -> list[AnchorPair]:
        path = self.inputs.anchors
        if path is None:
            cand = Path(self.scene_ref.splat_path).with_name("anchors.json")
            path = str(cand) if cand.is_file() else None
        if path is None:
            return []
        try:
            data = json.loads(Path(path).read_text())
            return [AnchorPair(splat=p["splat"], cloud=p["cloud"]) for p in data["pairs"]]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise DataError(path, f"anchors file is not {{\"pairs\": [{{\"splat\": [x,y,z], \"cloud\": [x,y,z]}}]}} ({exc})")

    # ---- plan ----------------------------------------------------------------------------------------
    def _step_plan(self) -> None:
        xyz = self.scene.xyz
        finite = np.isfinite(xyz).all(axis=1)
        if self.inputs.target_block is not None:
            lo = np.asarray(self.inputs.target_block["min"], float)
            hi = np.asarray(self.inputs.target_block["max"], float)
        else:
            lo, hi = xyz[finite].min(axis=0), xyz[finite].max(axis=0)
        in_block = finite & np.all((xyz >= lo) & (xyz <= hi), axis=1)
        if not in_block.any():
            raise InputError(f"target_block {lo.tolist()}..{hi.tolist()} contains no scan points")
        self.doc["block"] = {"min": lo.tolist(), "max": hi.tolist(), "points": int(in_block.sum())}
        self.doc["n_points"] = int(len(xyz))
        z = xyz[in_block, 2]
        self.doc["site"] = {"floor_z": float(np.percentile(z, 1)), "ceiling_z": float(np.percentile(z, 99))}
        from .planning import initial_looks

        L = self.loop
        looks, stations = initial_looks(xyz[in_block], lo, hi, self.doc["site"]["floor_z"], self.doc["site"]["ceiling_z"],
                                        self.sim, width=L.image_width, height=L.image_height, fov_deg=L.fov_deg,
                                        around=L.looks_around, up_looks=L.looks_up, max_stations=L.max_stations,
                                        ceiling=L.ceiling_looks > 0, max_ceiling_looks=L.ceiling_looks)
        self.doc["site"]["walls"] = site_walls(xyz[in_block])
        self.doc["site"]["stations"] = stations
        for cam in looks:
            self._enqueue("initial", cam, reason="initial look covering the target block")
        self.imap = InstanceMap(len(xyz))
        self.trace("plan", f"{len(looks)} initial looks from {len(stations)} stations cover the block {np.round(lo, 2).tolist()}..{np.round(hi, 2).tolist()} "
                   f"({int(in_block.sum())} scan points)", block=self.doc["block"], site=self.doc["site"],
                   cameras=[self._cam_cloud(c) for c in looks])
        self.doc["phase"] = "views"
        self.progress(8, "planned initial looks")

    def _enqueue(self, kind: str, cam: Camera, *, reason: str, target_key: str | None = None,
                 operation: dict | None = None, questions: list[dict] | None = None) -> None:
        vid = len(self.doc["views"]) + len(self.doc["pending"])
        self.doc["pending"].append({"id": vid, "kind": kind, "camera": camera_dict(cam), "reason": reason,
                                    "target_key": target_key, "operation": operation, "questions": questions or []})

    def _cam_cloud(self, cam: Camera) -> dict:
        """A splat-frame camera as the cloud-frame camera dict (K, world_to_camera, width, height)."""
        return {"width": cam.width, "height": cam.height, "K": [list(r) for r in cam.K],
                "world_to_camera": self.sim.camera_to_cloud(cam.world_to_camera_array).tolist()}

    # ---- views ---------------------------------------------------------------------------------------
    def _step_views(self) -> None:
        if not self.doc["pending"]:
            self.doc["phase"] = "reason"
            return
        spec = self.doc["pending"][0]
        if len(self.doc["views"]) >= self.loop.max_views:
            self.trace("view_skipped", f"view {spec['id']} not rendered: the job reached max_views={self.loop.max_views}",
                       view=spec["id"], target_key=spec["target_key"])
            self.doc["pending"] = []
            self.doc["phase"] = "reason"
            return
        self._process_view(spec)
        self.doc["pending"].pop(0)
        n_init = sum(1 for v in self.doc["views"] if v["kind"] == "initial")
        if self.doc["round"] == 0:
            total = max(1, n_init + sum(1 for p in self.doc["pending"] if p["kind"] == "initial"))
            self.progress(8 + 52 * n_init / total, f"view {spec['id']} done")
        else:
            self.progress(60 + 35 * min(1.0, self.doc["round"] / self.loop.max_rounds) * 0.99, f"view {spec['id']} done")

    def _process_view(self, spec: dict) -> None:
        vid = spec["id"]
        cam = camera_from(spec["camera"])
        L = self.loop
        t0 = time.perf_counter()
        gauss = self._gaussians() if L.render_normals else None
        if gauss is not None:
            from .normals import NORMAL_CHANNELS, camera_normals

            attrs = camera_normals(gauss[1], gauss[0], cam.world_to_camera_array)
            rr = self.ports.render(self.scene_ref, cam, attrs, NORMAL_CHANNELS)
        else:
            rr = self.ports.render(self.scene_ref, cam)
        self._timed("render", t0)
        rgb = np.asarray(rr.rgb, np.uint8)
        depth = np.asarray(rr.depth_m, np.float32)
        alpha = np.asarray(rr.alpha, np.float32)
        depth = np.where(alpha > 0.5, depth, np.nan).astype(np.float32)
        normals = None
        if gauss is not None and rr.attributes is not None:
            from .normals import pixel_normals

            normals = pixel_normals(np.asarray(rr.attributes, np.float32)[..., :3], alpha)
            normals[~np.isfinite(depth)] = 0.0
        rgb_path = self.ckpt.asset(f"views/{vid:03d}_rgb.png")
        atomic_write_bytes(rgb_path, overlay.png_bytes(rgb))
        self.trace("view", f"view {vid} ({spec['kind']}): {spec['reason']}", view=vid, kind=spec["kind"],
                   camera=self._cam_cloud(cam), target_key=spec["target_key"], operation=spec["operation"])

        t0 = time.perf_counter()
        ms = self.ports.segment(rgb, np.nan_to_num(depth, nan=0.0), cam, normals)
        self._timed("segment", t0)
        masks = ms.dense()
        scores = np.asarray(ms.scores, float)

        t0 = time.perf_counter()
        tol = L.point_tol_m / self.sim.scale
        pts_splat = self.scene.splat_xyz(self.sim)
        per_mask = assign_mask_points(masks, visible_pixels(cam.K_array, cam.world_to_camera_array, depth, pts_splat,
                                                            abs_tol=tol))
        self._timed("lift", t0)
        kept, records = [], []
        for i, (m, pts) in enumerate(zip(masks, per_mask)):
            rec = {"mask": i, "score": float(scores[i]), "pixels": int(m.sum()), "n_points": int(len(pts))}
            if rec["pixels"] == 0 or len(pts) < min(L.min_instance_points, L.min_device_points):
                rec["decision"] = "dropped: too few scan points behind the mask"
            else:
                rec["bbox"] = list(mask_bbox(m))
                rec["touches_border"] = touches_border(m)
                kept.append(i)
            records.append(rec)
        self.trace("masks", f"view {vid}: {len(masks)} masks, {len(kept)} kept with scan points behind them",
                   view=vid, masks=[{k: v for k, v in r.items()} for r in records])

        labels: dict[int, tuple[str, float]] = {}
        if kept:
            t0 = time.perf_counter()
            pipes = self._known_pipes()
            features = {}
            context = {}
            for n, i in enumerate(kept, start=1):
                pts = per_mask[i]
                prior = self.imap.overlapping(pts) if self.imap is not None else None
                if prior is not None:
                    # The mask continues an instance seen before: describe the whole object, not the fragment.
                    pts = np.union1d(pts, self.imap.points_of(prior))
                    context[n] = prior
                features[n] = self._features(pts, pipes, records[i]["pixels"], records[i]["bbox"])
            marked = overlay.draw_marks(rgb, masks[kept], list(range(1, len(kept) + 1)))
            atomic_write_bytes(self.ckpt.asset(f"views/{vid:03d}_marks.png"), overlay.png_bytes(marked))
            task = LabelMasksTask(image=marked, mask_ids=list(range(1, len(kept) + 1)),
                                  vocabulary=list(self.inputs.vocabulary), features=features)
            self.trace("prompt", f"view {vid}: asked the VLM to label {len(kept)} numbered masks with the vocabulary",
                       view=vid, mask_ids=task.mask_ids, vocabulary=task.vocabulary, features=features,
                       features_include_instance=context)
            ans = self.ports.label(task, L.vlm_deadline_s)
            self._timed("label", t0)
            vocab = set(self.inputs.vocabulary)
            for ml in ans.labels:
                if 1 <= ml.mask_id <= len(kept):
                    lab = ml.label if ml.label in vocab else "unknown"
                    labels[kept[ml.mask_id - 1]] = (lab, float(ml.probability))
            self.trace("answer", f"view {vid}: {ans.model} labelled {len(ans.labels)} masks", view=vid, model=ans.model,
                       labels=[{"mask_id": m.mask_id, "mask": kept[m.mask_id - 1] if 1 <= m.mask_id <= len(kept) else None,
                                "label": m.label, "probability": m.probability} for m in ans.labels])

        assert self.imap is not None
        for i in list(kept):
            lab, prob = labels.get(i, ("unknown", 0.0))
            rec = records[i]
            if rec["n_points"] < L.min_instance_points and not (lab in DEVICES and prob >= L.label_prob_min):
                rec.update({"label": lab, "probability": prob,
                            "decision": "dropped: too few scan points for anything but a device named with confidence"})
                kept.remove(i)
                continue
            ev = Evidence(view=vid, mask=i, score=rec["score"], label=lab, probability=prob,
                          n_points=rec["n_points"], truncated=rec["touches_border"])
            inst_id, decision = self.imap.add_observation(per_mask[i], ev)
            rec.update({"label": lab, "probability": prob, "instance": inst_id, "decision": decision})
        if kept:
            self.trace("merge", f"view {vid}: merged {len(kept)} masks into instances",
                       view=vid, merges=[{"mask": records[i]["mask"], "instance": records[i]["instance"],
                                          "label": records[i]["label"], "decision": records[i]["decision"]} for i in kept])
            captions = {n: records[i]["label"] for n, i in enumerate(kept, start=1)}
            lab_img = overlay.draw_marks(rgb, masks[kept], list(range(1, len(kept) + 1)), captions=captions)
            atomic_write_bytes(self.ckpt.asset(f"views/{vid:03d}_labels.png"), overlay.png_bytes(lab_img))

        self.doc["views"].append({
            "id": vid, "kind": spec["kind"], "reason": spec["reason"], "target_key": spec["target_key"],
            "operation": spec["operation"], "camera": spec["camera"], "camera_cloud": self._cam_cloud(cam),
            "rgb": f"views/{vid:03d}_rgb.png", "marks": f"views/{vid:03d}_marks.png" if kept else None,
            "labels_image": f"views/{vid:03d}_labels.png" if kept else None, "masks": records,
            "kept": [records[i]["mask"] for i in kept],
        })
        for q in spec.get("questions") or []:
            self._ask(q, vid)

    def _gaussians(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(means (N, 3), unit normals (N, 3)) of the splat's Gaussians in the splat frame, read once per job;
        None when the splat cannot be read here (the renderer then renders without normals)."""
        if not hasattr(self, "_gauss"):
            from asbuilt.core.scene import read_splat

            from .normals import gaussian_normals

            try:
                splat = read_splat(self.scene_ref.splat_path)
                self._gauss = (np.asarray(splat.means, np.float32), gaussian_normals(splat.quats, splat.scales))
            except (AsbuiltError, OSError) as exc:
                log.warning("no rendered normals for job %s: %s", self.doc["job_id"], exc)
                self._gauss = None
        return self._gauss

    def _features(self, pts: np.ndarray, pipes: list[dict], area_px: int, bbox) -> dict:
        """The geometry and appearance features of scan points `pts` that the VLM labels a mask from."""
        from asbuilt.core.features import segment_features

        site = self.doc["site"]
        walls = self._site_walls()
        return _plain(segment_features(
            self.scene.xyz[pts], self.scene.rgb[pts], floor_z=site["floor_z"], ceiling_z=site["ceiling_z"],
            walls=walls if len(walls) else None, pipes=pipes or None, mask_area_px=area_px, mask_bbox=bbox))

    def _site_walls(self) -> np.ndarray:
        """(W, 4) wall planes of the block found at planning (unit normals, cloud frame)."""
        return np.asarray(self.doc["site"].get("walls") or np.zeros((0, 4)), float).reshape(-1, 4)

    def _site_planes(self) -> np.ndarray:
        """(P, 4) planes of the block's walls, floor and ceiling (unit normals, cloud frame)."""
        site = self.doc["site"]
        return np.vstack([self._site_walls(), [[0, 0, 1, -site["floor_z"]], [0, 0, 1, -site["ceiling_z"]]]])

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
                    inst.evidence.append(Evidence(view=vid, mask=rec["mask"], score=rec["score"], label=lab,
                                                  probability=rec["probability"], n_points=rec["n_points"],
                                                  truncated=rec["touches_border"]))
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

    def _surface_handover(self) -> None:
        """Scan points standing off the walls, floor and ceiling go to the object beside them; clusters of them left
        over are tried as objects of their own (`_candidates`, kept from off_surface_prob_min: off the plane,
        the surface is no likelier than a doubtful object), else they go back to the surface."""
        from .surfaces import SURFACES, off_surface_candidates, reclaim_off_surface

        assert self.imap is not None
        planes = self._site_planes()
        gained = reclaim_off_surface(self.imap, self.scene.xyz, planes)
        if gained:
            self.trace("surfaces", f"handed {sum(gained.values())} points standing off the walls, floor and ceiling to "
                       f"the {len(gained)} objects beside them", gained={str(k): v for k, v in gained.items()})
        tried, kept = self._candidates(off_surface_candidates(self.imap, self.scene.xyz, planes),
                                       "points standing off a wall, floor or ceiling", set(SURFACES),
                                       min_prob=self.loop.off_surface_prob_min)
        if tried:
            self.trace("surfaces", f"{len(tried)} clusters stood off the walls, floor and ceiling; kept {len(kept)} "
                       f"the VLM named an object with probability {self.loop.off_surface_prob_min} or more, the rest "
                       "went back to the surface", candidates=tried, kept=kept)

    def _hidden_runs(self) -> None:
        """Straight runs standing alone off the surfaces among points a wall, floor or ceiling, an unknown or nobody
        holds (`pipes.hidden_runs`) are tried as pipes (`_candidates`): a riser on its clips that masks gave to
        the wall behind it or cut into unnamed pieces."""
        from .pipes import hidden_runs

        assert self.imap is not None
        refused = set(self.inputs.vocabulary) - {"pipe"}
        tried, kept = self._candidates(hidden_runs(self.imap, self.scene.xyz, self._site_planes()),
                                       "a straight run standing alone off the surfaces", refused)
        if tried:
            self.trace("pipe_runs", f"{len(tried)} straight runs stood alone off the walls, floor and ceiling among "
                       f"points no object held; the VLM named {len(kept)} a pipe", candidates=tried, kept=kept)

    def _drop_ends(self) -> None:
        """The free lower end of every drop (a vertical pipe hanging from the service zone, or an unnamed one seen
        with its head, which then makes most of it) is tried as the terminal device it should end with
        (`_candidates`), labelled with the drop down to it as the pipe it sits on (what is left of a drop seen mostly
        as its head is too short to be a known pipe); a drop with no device stays whole."""
        from .pipes import drop_ends
        from .surfaces import SURFACES

        assert self.imap is not None
        ceiling_z = self.doc["site"]["ceiling_z"]
        ends = (drop_ends(self.imap, self.scene.xyz, ceiling_z)
                + drop_ends(self.imap, self.scene.xyz, ceiling_z, labels=("unknown",), max_share=0.9))
        drops = []
        for end in ends:
            whole = self.imap.points_of(int(self.imap.owner[end[0]]))
            top = self.scene.xyz[whole][np.argmax(self.scene.xyz[whole, 2])]
            foot = self.scene.xyz[end].mean(axis=0)
            foot[2] = float(self.scene.xyz[end, 2].max())
            drops.append({"start": top.tolist(), "end": foot.tolist(), "radius": 0.0})
        tried, kept = self._candidates(ends, "the free lower end of a drop", set(SURFACES) | {"pipe"},
                                       extra_pipes=drops)
        if tried:
            self.trace("drop_ends", f"{len(tried)} drops end free in the air; the VLM named a device at the end of "
                       f"{len(kept)}", candidates=tried, kept=kept)

    def _drop_columns(self) -> None:
        """Plumb columns of points at the runs (`drops`): each drop hanging below a level run under the ceiling
        becomes a pipe of its own with its run's evidence and the head at its free lower end is tried as its
        terminal device (`_column_heads`); then each riser between a run and the one above it becomes a pipe
        with the upper run's evidence. The ids made go to doc["columns"], reported down to the columns'
        min_points."""
        from .drops import DropSettings, drop_columns, riser_columns

        assert self.imap is not None
        imap, xyz = self.imap, self.scene.xyz
        s = DropSettings()
        cols = drop_columns(imap, xyz, self.doc["site"]["ceiling_z"], s=s)
        made: dict[str, str] = {}
        for col in cols:
            col["drop_id"] = None
            if len(col["drop"]) >= s.min_points:
                col["drop_id"] = imap.split_off(col["run"], col["drop"])
                made[str(col["drop_id"])] = "drop"
        heads = [col for col in cols if len(col["head"]) >= s.min_points]
        kept, named = self._column_heads(heads, made)
        risers = riser_columns(imap, xyz, s=s, fixed=frozenset(int(k) for k in made))
        for col in risers:
            made[str(imap.split_off(col["upper"], col["points"]))] = "riser"
        self.doc["columns"] = made
        if cols:
            self.trace("drop_ends", f"{len(cols)} columns of points hang plumb below the runs: "
                       f"{sum(v == 'drop' for v in made.values())} drops cut off as pipes; the VLM named a device at "
                       f"the foot of {len(kept)} of {len(heads)}, {len(named)} too thinly scanned for it named by the "
                       "drop they end (flagged)", kept=kept, named=named, columns=made)
        if risers:
            self.trace("split_pipes", f"cut {len(risers)} risers off the runs: plumb columns of points between a run "
                       "and the one above it, where they meet seen from above",
                       risers=[int(k) for k, v in made.items() if v == "riser"])

    def _column_heads(self, cols: list[dict], made: dict[str, str]) -> tuple[list[int], list[int]]:
        """The heads at the feet of drop columns are tried as terminal devices (`_candidates`, each with its drop
        as the pipe it sits on). A head the VLM names a sprinkler with less than label_prob_min, or does not name
        (answers 'unknown') while it holds fewer than min_device_points (too few for its shape descriptors), is
        named by the drop it ends too: a sprinkler at drop_head_probability at least (flagged) with the mask score
        of the run the drop hangs from; one the VLM refuses otherwise joins its drop. Returns (kept, named)."""
        from .lifting import Instance
        from .surfaces import SURFACES

        assert self.imap is not None
        imap, xyz, L = self.imap, self.scene.xyz, self.loop
        segs = []
        for col in cols:
            q = xyz[col["points"]]
            foot = xyz[col["head"]].mean(axis=0)
            foot[2] = float(xyz[col["head"], 2].max())
            segs.append({"start": q[np.argmax(q[:, 2])].tolist(), "end": foot.tolist(), "radius": 0.0})
        tried, kept = self._candidates([col["head"] for col in cols], "the free lower end of a drop hanging below a "
                                       "run", set(SURFACES) | {"pipe"}, extra_pipes=segs)
        named = []
        for new, col in zip(tried, cols):
            head = col["head"]
            asked = self._relabel_record(new)
            if new in kept:
                made[str(new)] = "head"
            elif asked is not None and (asked[1]["label"] == "sprinkler" or len(head) < L.min_device_points
                                        and asked[1]["label"] == "unknown"):
                vid, rec = asked
                seen = dict(view=vid, mask=rec["mask"], n_points=len(head), truncated=rec["touches_border"])
                imap.instances[new] = Instance(new, [
                    Evidence(**seen, score=rec["score"], label="unknown", probability=rec["probability"]),
                    Evidence(**seen, score=imap.instances[col["run"]].best_score, label="sprinkler",
                             probability=L.drop_head_probability)])
                imap.owner[head] = new
                made[str(new)] = "head"
                named.append(new)
            elif col["drop_id"] is not None:
                imap.owner[head] = col["drop_id"]
        return kept, named

    def _relabel_record(self, inst_id: int) -> tuple[int, dict] | None:
        """(view id, mask record) of the last time `_relabel` drew instance inst_id on a view; None if never."""
        for view in reversed(self.doc["views"]):
            for rec in reversed(view["masks"]):
                if rec.get("instance") == inst_id:
                    return view["id"], rec
        return None

    def _inline_devices(self) -> None:
        """Bulges on pipe runs that no branch leaves (`pipes.inline_bulges`: an inline valve that masks gave to its
        pipe) are tried as devices (`_candidates`), labelled with the run as the pipe they sit on; what the VLM
        names a pipe goes back to the run."""
        from .pipes import inline_bulges
        from .surfaces import SURFACES

        assert self.imap is not None
        bulges = inline_bulges(self.imap, self.scene.xyz, self._site_planes())
        tried, kept = self._candidates([b["points"] for b in bulges], "a bulge on a pipe run that no branch leaves",
                                       set(SURFACES) | {"pipe"}, extra_pipes=[b["segment"] for b in bulges])
        if tried:
            self.trace("inline_devices", f"{len(tried)} pipe runs bulge where no branch leaves them; the VLM named a "
                       f"device on {len(kept)}", candidates=tried, kept=kept)

    def _grow_runs(self) -> None:
        """Pipe runs take the points on their own axis that no pipe holds (`pipes.grow_along_axes`): the stretches
        between a riser's pieces that masks gave to the wall behind it, to unknowns or to nobody."""
        from .pipes import grow_along_axes

        assert self.imap is not None
        grown = grow_along_axes(self.imap, self.scene.xyz, self._site_planes())
        if grown:
            self.trace("pipe_runs", f"{len(grown)} pipe runs took {sum(grown.values())} points on their axes that no "
                       "pipe held", grown={str(k): v for k, v in grown.items()})

    def _free_pieces(self) -> None:
        """Clusters of scan points no instance owns are tried as objects of their own (`_candidates`): large ones
        (`surfaces.free_clusters`: a plate no mask covered) as anything but a surface or a pipe, then small ones
        touching a pipe (`pipes.free_pieces_on_pipes`: a drop or a head every mask left out) as a pipe or a
        terminal device; those still left that hang below a level pipe run are its drops (`pipes.free_drops`)."""
        from .pipes import free_drops, free_pieces_on_pipes
        from .surfaces import SURFACES, free_clusters

        assert self.imap is not None
        planes = self._site_planes()
        tried, kept = self._candidates(free_clusters(self.imap, self.scene.xyz, planes), "free scan points",
                                       set(SURFACES) | {"pipe"})
        if tried:
            self.trace("free_pieces", f"{len(tried)} large clusters of free scan points; the VLM named {len(kept)} "
                       "with confidence", candidates=tried, kept=kept)
        groups = free_pieces_on_pipes(self.imap, self.scene.xyz, planes, min_points=self.loop.min_device_points)
        refused = set(self.inputs.vocabulary) - {"pipe", *DEVICES}
        tried, kept = self._candidates(groups, "free scan points touching a pipe", refused)
        if tried:
            self.trace("free_pieces", f"{len(tried)} clusters of free scan points touch the pipes; the VLM named "
                       f"{len(kept)} a pipe or a device", candidates=tried, kept=kept)
        drops = free_drops(self.imap, self.scene.xyz, planes)
        if drops:
            self.trace("free_pieces", f"{len(drops)} clusters of free scan points left hang plumb below a level pipe "
                       "run: drops of it, pipes with its evidence", drops=drops)

    def _stub_heads(self, stubs: list[dict]) -> None:
        """The lower end of every thinly scanned drop (`pipes.stub_heads`) is tried as the terminal device it should
        end with (`_candidates`), labelled with the drop as the pipe it sits on."""
        from .pipes import stub_heads
        from .surfaces import SURFACES

        assert self.imap is not None
        heads = stub_heads(self.imap, self.scene.xyz, stubs)
        if not heads:
            return
        tried, kept = self._candidates([h for h, _ in heads], "the lower end of a drop too thinly scanned to be a run",
                                       set(SURFACES) | {"pipe"}, extra_pipes=[seg for _, seg in heads])
        self.trace("drop_ends", f"{len(tried)} thinly scanned drops hang from the runs; the VLM named a device at the "
                   f"end of {len(kept)}", candidates=tried, kept=kept)

    def _hidden_plates(self) -> list[np.ndarray]:
        """Plates of the splat around the partition instances that the scan did not see (`plates.hidden_plates`),
        (G, 3) cloud-frame Gaussian means each; none without the splat's Gaussians, which are brought into the cloud
        frame once per job."""
        from .plates import hidden_plates

        assert self.imap is not None
        part = np.isin(self.imap.owner, [i for i, inst in self.imap.instances.items() if inst.label == "partition"])
        if not part.any():
            return []
        if not hasattr(self, "_gauss_cloud"):
            gauss = self._gaussians()
            self._gauss_cloud = None if gauss is None else (
                self.sim.to_cloud(gauss[0]), np.asarray(gauss[1], float) @ self.sim.rotation.T)
        if self._gauss_cloud is None:
            return []
        return hidden_plates(*self._gauss_cloud, self.scene.xyz, self.scene.xyz[part])

    def _seam_apart(self, a: int, b: int) -> bool:
        """Two partition instances with a seam between them, or a plate abutting both, stay two plates; the scan
        points of other instances near them count as seen into a seam, the other partitions near them as plates
        that may abut. Two pipes on the two sides of a wall they pass through stay two pipes."""
        from .plates import PlateSettings, near_box, seam_between
        from .walls import wall_sides

        assert self.imap is not None
        label = self.imap.instances[a].label
        if not self.loop.recut_by_geometry or label not in ("partition", "pipe"):
            return False
        xyz, owner = self.scene.xyz, self.imap.owner
        if label == "pipe":
            ia, ib = self.imap.points_of(a), self.imap.points_of(b)
            side = wall_sides(xyz, xyz[np.r_[ia, ib]], self._site_walls())[0]
            return bool(np.bincount(side[:len(ia)]).argmax() != np.bincount(side[len(ia):]).argmax())
        pa, pb = xyz[self.imap.points_of(a)], xyz[self.imap.points_of(b)]
        rest = near_box(xyz, np.vstack([pa, pb]), PlateSettings().seam_behind_m) & (owner != a) & (owner != b)
        others = np.unique(owner[rest & (owner >= 0)])
        cutters = [xyz[self.imap.points_of(int(i))] for i in others if self.imap.instances[int(i)].label == "partition"]
        both = np.vstack([pa, pb])
        cutters += [q for q in self._hidden if near_box(q, both, PlateSettings().link_m).any()]
        return seam_between(pa, pb, context=xyz[rest], cutters=cutters)

    def _recut_runs(self) -> None:
        """Pipe instances re-cut into straight joint-to-joint runs; unknown instances that are a pipe run plus the
        surface behind it, or straight runs touching a pipe (a junction's stub, drop and head seen apart from the
        run), cut to their runs and labelled again."""
        from .pipes import resegment_pipes, split_off_runs, touching_pipes
        from .recut import split_off_fixtures

        assert self.imap is not None
        planes = self._site_planes()
        fresh: list[int] = []
        parts: list[int] = []
        unknown = [i.id for i in self.imap.instances.values() if i.label == "unknown"]
        on_pipes = touching_pipes(self.imap, self.scene.xyz, unknown)
        for inst_id in unknown:
            made = split_off_runs(self.imap, inst_id, self.scene.xyz, planes,
                                  min_surface=0.0 if inst_id in on_pipes else 0.35)
            fresh.extend(r["instance"] for r in made if r["points"] >= self.loop.min_instance_points)
            if not made:
                made = split_off_fixtures(self.imap, inst_id, self.scene.xyz, planes)
                parts.extend(r["instance"] for r in made if r["points"] >= self.loop.min_instance_points)
        if fresh:
            self.trace("pipe_runs", f"cut {len(fresh)} straight runs out of unknown instances that held a pipe and the "
                       "surface behind it, or touched a pipe", instances=fresh)
            self._relabel(fresh, "straight runs cut out of an unknown instance")
        if parts:
            self.trace("fixtures", f"cut {len(parts)} separate fixtures out of unknown instances that held several and "
                       "the surface between them", instances=parts)
            self._relabel(parts, "fixtures cut out of an unknown instance")
        runs = resegment_pipes(self.imap, self.scene.xyz, planes)
        if runs:
            self.trace("pipe_runs", f"re-cut the pipe instances' points into {len(runs)} straight runs from joint "
                       "to joint", runs=runs)
            self._relabel_doubtful_runs(runs)

    def _split_fixture_rows(self) -> None:
        """Basin and urinal instances too large for one fixture are cut into the fixtures they hold
        (`recut.split_fixture_rows`)."""
        from .recut import split_fixture_rows

        assert self.imap is not None
        made = split_fixture_rows(self.imap, self.scene.xyz, self._site_planes())
        if made:
            self.trace("fixtures", f"cut basin and urinal instances too large for one fixture (a mask over a row of "
                       f"them and the wall between) into {len(made)} fixtures", instances=made)

    def _pipes_off_surfaces(self) -> None:
        """Pipe instances give the wall, floor and ceiling points they hold back (`pipes.surface_points_back`)."""
        from .pipes import surface_points_back

        assert self.imap is not None
        back = surface_points_back(self.imap, self.scene.xyz, self._site_planes())
        if back:
            self.trace("surfaces", f"{len(back)} pipe instances gave {sum(back.values())} points lying on a wall, "
                       "floor or ceiling plane back to that surface", given={str(k): v for k, v in back.items()})

    def _relabel_doubtful_runs(self, runs: list[dict]) -> None:
        """Runs re-cut out of pipe instances whose label is in doubt are labelled again on their own points (the
        VLM saw them inside a larger, mixed mask); a run is asked again only when its points changed by more
        than a fifth since it was last asked."""
        assert self.imap is not None
        L = self.loop
        asked = self.doc.setdefault("runs_relabelled", {})
        doubtful = []
        for r in runs:
            inst = self.imap.instances.get(r["instance"])
            if inst is None or r["points"] < L.min_instance_points or inst.confident(L.mask_score_min, L.label_prob_min):
                continue
            before = asked.get(str(inst.id))
            if before is not None and abs(r["points"] - before) <= 0.2 * before:
                continue
            doubtful.append(inst.id)
            asked[str(inst.id)] = r["points"]
        if doubtful:
            self._relabel(doubtful, "straight runs whose label is in doubt, on their own points")

    def _small_device(self, inst) -> bool:
        """True for an instance the VLM named a terminal device or a pipe (a short drop) with confidence: kept below
        min_instance_points."""
        return inst.label in (*DEVICES, "pipe") and inst.probability >= self.loop.label_prob_min

    def _relabel_unknowns(self) -> None:
        """Instances nobody named (every answer 'unknown') are labelled again on their own points once the round's
        re-cuts have settled, measured against the pipes known by then (a sprinkler head seen before its drop
        was a pipe is 'unknown'); only a terminal device named with confidence is taken (other answers on such
        leftovers, mostly pieces of a window or a lamp, are not), and an instance is asked again only when its
        points changed by more than a fifth."""
        assert self.imap is not None
        L = self.loop
        asked = self.doc.setdefault("unknowns_relabelled", {})
        ask = []
        counts = np.bincount(self.imap.owner[self.imap.owner >= 0], minlength=self.imap.next_id)
        for inst in self.imap.instances.values():
            n = int(counts[inst.id])
            if inst.label != "unknown" or n < L.min_instance_points:
                continue
            before = asked.get(str(inst.id))
            if before is not None and abs(n - before) <= 0.2 * before:
                continue
            ask.append(inst.id)
            asked[str(inst.id)] = n
        if not ask:
            return
        n_before = {i: len(self.imap.instances[i].evidence) for i in ask}
        for g in self._relabel(ask, "instances nobody named, on their own points against the pipes known now"):
            if not (g["label"] in DEVICES and g["probability"] >= L.label_prob_min):
                inst = self.imap.instances[g["instance"]]
                inst.evidence = inst.evidence[:n_before[inst.id]]
                view = next(v for v in self.doc["views"] if v["id"] == g["view"])
                view["masks"][g["mask"]]["decision"] = "answer not taken: only a device named with confidence is"

    def _unknown_cores(self) -> None:
        """The part of an unknown instance standing off the walls, floor and ceiling (`recut.off_plane_core`: a
        basin or a pipe that a mask joined to the wall behind it) is tried as an object of its own (`_candidates`;
        not as a surface, nor as a window or door, whose off-plane parts are pieces of them), once per change of
        more than a fifth of the instance's points."""
        from .recut import off_plane_core
        from .surfaces import SURFACES

        assert self.imap is not None
        planes = self._site_planes()
        asked = self.doc.setdefault("unknown_cores", {})
        groups = []
        for inst in [i for i in self.imap.instances.values() if i.label == "unknown"]:
            n = len(self.imap.points_of(inst.id))
            before = asked.get(str(inst.id))
            if before is not None and abs(n - before) <= 0.2 * before:
                continue
            asked[str(inst.id)] = n
            core = off_plane_core(self.imap, inst.id, self.scene.xyz, planes)
            if core is not None:
                groups.append(core)
        tried, kept = self._candidates(groups, "the part of an unnamed instance standing off the surfaces",
                                       set(SURFACES) | {"window", "door"})
        if tried:
            self.trace("fixtures", f"{len(tried)} unnamed instances stood partly off the walls, floor and ceiling; "
                       f"the VLM named {len(kept)} of those parts with confidence", candidates=tried, kept=kept)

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

    # ---- reasoning, checks and operations -------------------------------------------------------------
    def _instance_inputs(self) -> tuple[list[InstanceInput], list[Camera]]:
        assert self.imap is not None
        cams = [Camera(**{**v["camera_cloud"]}) for v in self.doc["views"]]
        by_view = {v["id"]: v for v in self.doc["views"]}
        out = []
        rng = np.random.default_rng(0)
        for inst in self.imap.instances.values():
            idx = self.imap.points_of(inst.id)
            if len(idx) == 0:
                continue
            if len(idx) > 4000:
                idx = np.sort(rng.choice(idx, 4000, replace=False))
            views = []
            for e in inst.evidence:
                rec = by_view[e.view]["masks"][e.mask]
                views.append(InstanceView(view_id=e.view, mask_score=min(1.0, max(0.0, e.score)), bbox=tuple(rec["bbox"]),
                                          touches_border=bool(rec["touches_border"]), pixels=rec["pixels"]))
            out.append(InstanceInput(id=inst.id, label=inst.label, label_probability=min(1.0, inst.probability),
                                     mask_score=min(1.0, inst.best_score), points=self.scene.xyz[idx], views=views))
        return out, cams

    def _reason(self) -> ReasonResult:
        insts, cams = self._instance_inputs()
        site = self.doc["site"]
        b = self.doc["block"]
        req = ReasonRequest(instances=insts, cameras=cams, verified=dict(self.doc["verified"]), job_id=self.doc["job_id"],
                            site=SiteContext(floor_z=site.get("floor_z"), ceiling_z=site.get("ceiling_z"),
                                             block_min=tuple(b["min"]), block_max=tuple(b["max"])))
        t0 = time.perf_counter()
        res = self.ports.reason(req)
        self._timed("reason", t0)
        return res

    def _ask(self, q: dict, view_id: int) -> None:
        """Send one verify question to the VLM on view `view_id`'s image and store the answer."""
        view = next(v for v in self.doc["views"] if v["id"] == view_id)
        rgb = overlay.read_png(self.ckpt.dir / view["rgb"])
        region = q.get("region")
        if region is None or q.get("view_id") != view_id:
            region = self._region_around(q["point"], view)
        h, w = rgb.shape[:2]
        x0, y0, x1, y1 = (int(np.clip(region[0], 0, w - 1)), int(np.clip(region[1], 0, h - 1)),
                          int(np.clip(region[2], 1, w)), int(np.clip(region[3], 1, h)))
        if x1 <= x0 or y1 <= y0:
            x0, y0, x1, y1 = 0, 0, w, h
        t0 = time.perf_counter()
        ans = self.ports.verify(VerifyTask(image=rgb, region=(x0, y0, x1, y1), question=q["question"],
                                           evidence=_plain(q.get("evidence") or {})), self.loop.vlm_deadline_s)
        self._timed("verify", t0)
        self.doc["verified"][q["id"]] = bool(ans.answer)
        self.doc["asked"][q["id"]] = {"view": view_id, "region": [x0, y0, x1, y1], "answer": bool(ans.answer),
                                      "probability": ans.probability, "rationale": ans.rationale, "model": ans.model,
                                      "question": q["question"], "check": q.get("check")}
        self.trace("verify", f"asked on view {view_id}: {q['question']} → {'yes' if ans.answer else 'no'} "
                   f"({ans.probability:.2f}; {ans.rationale})", question_id=q["id"], check=q.get("check"), view=view_id,
                   region=[x0, y0, x1, y1], answer=bool(ans.answer), probability=ans.probability,
                   rationale=ans.rationale, model=ans.model)

    def _region_around(self, point: list[float], view: dict, half: int = 0) -> list[int]:
        cam = Camera(**view["camera_cloud"])
        from .lifting import project_points

        uv, z = project_points(cam.K_array, cam.world_to_camera_array, np.asarray(point, float)[None])
        half = half or max(16, min(cam.width, cam.height) // 6)
        if not (np.isfinite(z[0]) and z[0] > 0):
            return [0, 0, cam.width, cam.height]
        u, v = uv[0]
        return [int(u - half), int(v - half), int(u + half), int(v + half)]

    def _step_reason(self) -> None:
        assert self.imap is not None
        self.doc["round"] += 1
        rnd = self.doc["round"]
        L = self.loop
        dropped = self.imap.prune(L.min_instance_points, min_small=L.min_device_points, small_ok=self._small_device)
        if dropped:
            self.trace("prune", f"dropped {len(dropped)} instances left with fewer than {L.min_instance_points} points",
                       instances=dropped)
        if L.recut_by_geometry:
            from .plates import resegment_plates

            self._recut_runs()
            self._pipes_off_surfaces()
            self._split_fixture_rows()
            self._hidden = self._hidden_plates()
            cut = resegment_plates(self.imap, self.scene.xyz, hidden=self._hidden)
            if cut:
                self.trace("plates", f"re-cut partition instances into {len(cut)} single plates ({len(self._hidden)} "
                           "plates the splat holds and the scan did not see among the cutters)", plates=cut)
            self._surface_handover()
            self._hidden_runs()
            self._free_pieces()
            self._drop_ends()
            self._inline_devices()
            self._grow_runs()
        tees = self.doc.setdefault("tees", [])
        joined = merge_coplanar_fragments(self.imap, self.scene.xyz, apart=self._seam_apart, known_joints=tees)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} coplanar touching fragments of the same label",
                       pairs=[list(p) for p in joined])
        joined = merge_compact_fragments(self.imap, self.scene.xyz)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} touching fragments of one compact fixture",
                       pairs=[list(p) for p in joined])
        joined = join_sanitary_pieces(self.imap, self.scene.xyz)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} small pieces named basin or urinal to the fixture of "
                       "the other kind that they touch and fit (a urinal's rim seen alone and named a basin)",
                       pairs=[list(p) for p in joined])
        if L.recut_by_geometry:
            from .assembly import assemble, fill_opening, join_trims, trim_to_opening
            from .pipes import absorb_pipe_pieces, fittings_not_devices

            for host in ("window", "door", "light"):
                joined = assemble(self.imap, self.scene.xyz, host, weak_below=L.report_min_probability)
                if joined:
                    self.trace("assemble", f"joined {len(joined)} pieces lying in a {host}'s plane and outline to the "
                               f"{host}", pairs=[list(p) for p in joined])
            joined = join_trims(self.imap, self.scene.xyz, weak_below=L.report_min_probability)
            if joined:
                self.trace("assemble", f"joined {len(joined)} bars running along a window's edges (its head, sill "
                           "or jambs) to the window", pairs=[list(p) for p in joined])
            for host, grow_m in (("window", 0.03), ("door", 0.1)):
                trimmed = trim_to_opening(self.imap, self.scene.xyz, self._site_walls(), label=host, grow_m=grow_m)
                if trimmed:
                    self.trace("assemble", f"gave the wall face around {len(trimmed)} {host}s' openings back to the "
                               "wall", **{f"{host}s": {str(k): v for k, v in trimmed.items()}})
            filled = fill_opening(self.imap, self.scene.xyz, self._site_walls())
            if filled:
                self.trace("assemble", f"{len(filled)} windows took {sum(filled.values())} points recessed in their "
                           "openings that a wall held", windows={str(k): v for k, v in filled.items()})
            joined = absorb_pipe_pieces(self.imap, self.scene.xyz, walls=self._site_walls())
            if joined:
                self.trace("merge_fragments", f"joined {len(joined)} small pipe pieces to the run whose axis holds "
                           "them", pairs=[list(p) for p in joined])
            back = fittings_not_devices(self.imap, self.scene.xyz)
            if back:
                self.trace("merge_fragments", f"gave {len(back)} 'valves' and 'sprinklers' hugging a pipe (a collar, "
                           "a clamp, an elbow, a stretch of the run; no valve body bulging out, no head below a drop) "
                           "back to that pipe", pairs=[list(p) for p in back])
        cut = split_pipes_at_junctions(self.imap, self.scene.xyz, known_joints=tees)
        if cut:
            self.trace("split_pipes", f"cut {len(cut)} pipe segments off runs at tees and devices (one segment per "
                       "joint-to-joint run)", pairs=[list(p) for p in cut])
        if L.recut_by_geometry:
            from .pipes import branch_stubs, bridge_runs, cut_at_branches, stripes_to_surfaces
            from .recut import grow_fixtures
            from .surfaces import dim_lights, flat_doors
            from .stubs import stubs_beyond_devices
            from .walls import cut_at_walls

            planes = self._site_planes()
            stubs = branch_stubs(self.imap, self.scene.xyz, planes)
            cut = cut_at_branches(self.imap, self.scene.xyz, stubs)
            tees.extend(c["cut_at"] for c in cut)
            if cut:
                self.trace("split_pipes", f"cut {len(cut)} pipe runs where a branch too thinly scanned to be a run "
                           "of its own leaves them (a drop, a riser)", cuts=cut)
            self._stub_heads(stubs)
            back = stripes_to_surfaces(self.imap, self.scene.xyz, planes)
            if back:
                self.trace("surfaces", f"gave {len(back)} 'pipes' lying on a wall, floor or ceiling plane back to "
                           "that surface (a bar among them standing off it stays a pipe)",
                           pairs=[list(p) for p in back])
            self._relabel_unknowns()
            self._unknown_cores()
            grown = grow_fixtures(self.imap, self.scene.xyz, planes)
            if grown:
                self.trace("merge_fragments", f"grew {len(grown)} fixtures over the free scan points and small "
                           "pieces beside them", grown=grown)
            back = dim_lights(self.imap, self.scene.xyz, self.scene.rgb)
            if back:
                self.trace("surfaces", f"gave {len(back)} 'lights' lying in the ceiling's plane, no brighter than the "
                           "ceiling around them, back to the ceiling", pairs=[[k, v] for k, v in back.items()])
            back = flat_doors(self.imap, self.scene.xyz, self._site_walls())
            if back:
                self.trace("surfaces", f"gave {len(back)} 'doors' lying flat in their wall's face (no leaf set back "
                           "or standing proud, no frame standing out) back to the wall",
                           pairs=[[k, v] for k, v in back.items()])
            bridged = bridge_runs(self.imap, self.scene.xyz, planes, known_joints=tees)
            if bridged:
                self.trace("merge_fragments", f"joined {len(bridged)} pairs of collinear pipe pieces across the stretch "
                           "of their run that an unknown or another object held between them",
                           pairs=[[a, b] for a, b, _ in bridged], points=[n for _, _, n in bridged])
            cut = cut_at_walls(self.imap, self.scene.xyz, self._site_walls())
            if cut:
                self.trace("split_pipes", f"cut {len(cut)} pieces off pipe runs where they pass through a wall (a "
                           "pipe of its own on each side)", cuts=cut)
            made = stubs_beyond_devices(self.imap, self.scene.xyz, planes)
            if made:
                self.trace("pipe_runs", f"{len(made)} pipes read from the free points on a run's axis between its "
                           "valve and the wall the run enters", stubs=made)
            self._drop_columns()
        res = self._reason()
        for _ in range(3):
            new = [q for q in res.questions if q.id not in self.doc["verified"] and q.view_id is not None
                   and q.after_operation is None and any(v["id"] == q.view_id for v in self.doc["views"])]
            if not new:
                break
            for q in new:
                self._ask(q.model_dump(mode="json"), q.view_id)
            res = self._reason()
        self.doc["reason"] = res.model_dump(mode="json")
        for s in res.steps:
            self.trace("check", f"{s.check} on {s.subject}: {s.result} — {s.reason}", check=s.check, subject=s.subject,
                       result=s.result, inputs=s.inputs, round=rnd)
        for h in res.hypotheses:
            self.trace("hypothesis", h.text, hypothesis_id=h.id, instance=h.instance_id, point=list(h.point),
                       status=h.status, round=rnd)

        crit = self._criteria(res)
        self.trace("stop_check", f"round {rnd}: masks ≥ {L.mask_score_min} and labels ≥ {L.label_prob_min}: "
                   f"{crit['confident']} ({len(crit['ambiguous'])} ambiguous); dangling ends: {crit['dangling']}; "
                   f"coverage {crit['coverage']:.3f} (threshold {L.coverage_threshold})", round=rnd, **crit)
        if crit["confident"] and crit["dangling"] == 0 and crit["coverage"] >= L.coverage_threshold:
            return self._stop("converged: every kept mask is confident, no dangling ends, coverage "
                              f"{crit['coverage']:.3f} ≥ {L.coverage_threshold}", crit)
        if rnd >= L.max_rounds:
            return self._stop(f"round limit {L.max_rounds} reached", crit)
        n_ops = self._plan_operations(res, crit)
        if n_ops == 0:
            if len(self.doc["views"]) >= L.max_views:
                return self._stop(f"view budget spent (max_views={L.max_views}) with targets still open", crit)
            return self._stop(f"no operation left to try: every open target used its N_max={L.n_max} operations", crit)
        self.doc["phase"] = "views"
        self.progress(60 + 35 * min(1.0, rnd / L.max_rounds), f"round {rnd}: {n_ops} operations")

    def _criteria(self, res: ReasonResult) -> dict:
        assert self.imap is not None
        L = self.loop
        ambiguous = [i.id for i in self.imap.instances.values() if not i.confident(L.mask_score_min, L.label_prob_min)]
        dangling = [e for e in res.ends if e.status in ("pending", "unexplained")]
        b = self.doc["block"]
        xyz = self.scene.xyz
        lo, hi = np.asarray(b["min"]), np.asarray(b["max"])
        in_block = np.isfinite(xyz).all(axis=1) & np.all((xyz >= lo) & (xyz <= hi), axis=1)
        recognised = np.zeros(self.imap.next_id + 1, bool)
        for inst in self.imap.instances.values():
            recognised[inst.id] = inst.label != "unknown"
        owner = self.imap.owner
        ok = (owner >= 0) & recognised[np.maximum(owner, 0)]
        cov = float((ok & in_block).sum() / max(1, in_block.sum()))
        return {"confident": not ambiguous, "ambiguous": ambiguous, "dangling": len(dangling),
                "dangling_ends": [f"{e.instance_id}:{e.end}" for e in dangling], "coverage": cov,
                "instances": len(self.imap.instances)}

    # ---- stop and results ------------------------------------------------------------------------------
    def _stop(self, reason: str, crit: dict) -> None:
        self.doc["stop"] = {"reason": reason, "round": self.doc["round"], "views": len(self.doc["views"]), **crit}
        self.trace("stop", f"stopped: {reason}", **self.doc["stop"])
        self.doc["phase"] = "finalize"
        self.progress(95, "stopped: " + reason)

    def _step_finalize(self) -> None:
        from .results import write_results

        t0 = time.perf_counter()
        files = write_results(self)
        self._timed("results", t0)
        self.doc["results"] = files
        self.doc["phase"] = "done"
        self.doc["progress"] = 100.0
        self.doc["status"] = "successful"
        self.doc["finished"] = time.time()
        self.doc["message"] = self.doc["stop"]["reason"] if self.doc.get("stop") else "done"
        self.emit("progress", "results written", {"results": files})
        self.emit("status", self.doc["message"], {"status": "successful", "results": files})


def site_walls(xyz: np.ndarray, *, max_planes: int = 10, min_share: float = 0.02, dist_m: float = 0.03) -> list[list[float]]:
    """Vertical planes (a, b, c, d with a·x + b·y + c·z + d = 0, unit normal) holding ≥ min_share of the (N, 3)
    block points: the room's walls, found by repeated seeded RANSAC on a subsample."""
    from asbuilt.core.planes import ransac_plane

    pts = xyz[np.isfinite(xyz).all(axis=1)]
    if len(pts) > 40000:
        pts = pts[np.random.default_rng(0).choice(len(pts), 40000, replace=False)]
    n0 = len(pts)
    walls: list[list[float]] = []
    for k in range(max_planes):
        if len(pts) < max(50, min_share * n0):
            break
        plane, inl = ransac_plane(pts, dist_m, seed=k)
        if len(inl) < min_share * n0:
            break
        if abs(float(plane[2])) < 0.2:
            walls.append([float(v) for v in plane])
        keep = np.ones(len(pts), bool)
        keep[inl] = False
        pts = pts[keep]
    return walls


def _plain(obj: Any) -> Any:
    """JSON-able copy of nested data with numpy values turned into Python ones."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
