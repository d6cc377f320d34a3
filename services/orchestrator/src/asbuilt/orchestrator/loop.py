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

from asbuilt.core.errors import AsbuiltError, Cancelled, DataError, InputError
from asbuilt.core.logging import get_logger
from asbuilt.core.messages import AnchorPair, Camera, LabelMasksTask, SceneRef, VerifyTask
from asbuilt.core.messages.reasoner import InstanceInput, InstanceView, ReasonRequest, ReasonResult, SiteContext

from . import overlay
from .lifting import Evidence, InstanceMap, Similarity, assign_mask_points, touches_border, visible_pixels
from .operations import OperationPlanning, camera_dict, camera_from
from .overlay import mask_bbox
from .ports import Ports
from .relabel import Relabelling
from .rounds import GeometricSteps
from .settings import DEVICES, LoopSettings, SegmentInputs, parse_inputs
from .state import Checkpoint, atomic_write_bytes

log = get_logger(__name__)

EmitFn = Callable[[dict], None]
PHASES = ("align", "plan", "views", "reason", "finalize", "done")
BOX_GROW_M = 0.02
"""Margin (m) of the box around a segment whose scan points' colours the labeller sees (`box_dark_share`)."""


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
        self._by_x: np.ndarray | None = None
        self._x_sorted: np.ndarray | None = None

    def in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Indices (ascending) of the scan points inside the axis-aligned box [lo, hi] (metres, cloud frame), found
        in the slab of x the box spans through an index of the finite points sorted by x, built once."""
        if self._by_x is None:
            finite = np.nonzero(np.isfinite(self.xyz).all(axis=1))[0]
            self._by_x = finite[np.argsort(self.xyz[finite, 0], kind="stable")]
            self._x_sorted = self.xyz[self._by_x, 0]
        a = int(np.searchsorted(self._x_sorted, lo[0], side="left"))
        b = int(np.searchsorted(self._x_sorted, hi[0], side="right"))
        cand = self._by_x[a:b]
        q = self.xyz[cand]
        return np.sort(cand[np.all((q >= lo) & (q <= hi), axis=1)])

    def splat_xyz(self, sim: Similarity) -> np.ndarray:
        """The scan's points in the splat frame (N, 3)."""
        if self._splat_xyz is None or self._sim is not sim:
            self._splat_xyz = sim.to_splat(self.xyz)
            self._sim = sim
        return self._splat_xyz


class SegmentJob(Relabelling, GeometricSteps, OperationPlanning):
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
        self._room_walls: np.ndarray | None = None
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
                                        ceiling=L.ceiling_looks > 0, ceiling_per_station=L.ceiling_looks)
        site = self.doc["site"]
        site["walls"] = site_walls(xyz[in_block], site["floor_z"], site["ceiling_z"])
        site["wall_spans"] = wall_spans(xyz[in_block], np.asarray(site["walls"]), site["floor_z"], site["ceiling_z"])
        site["stations"] = stations
        n_stations = sum(1 for s in stations if "clearance_m" in s)
        self.doc["view_budget"] = min(L.max_views, L.views_per_station * max(L.max_stations, n_stations))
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

    @property
    def view_budget(self) -> int:
        """Views this job may render: views_per_station for each station its block needed (at least
        max_stations of them), never more than max_views."""
        L = self.loop
        return int(self.doc.get("view_budget", min(L.max_views, L.views_per_station * L.max_stations)))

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
        if len(self.doc["views"]) >= self.view_budget:
            self.trace("view_skipped", f"view {spec['id']} not rendered: the job spent its {self.view_budget} views",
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
        """The geometry and appearance features of scan points `pts` that the VLM labels a mask from, with the
        colours of every scan point inside their bounding box grown by BOX_GROW_M (a grille's slots that another
        instance holds)."""
        from asbuilt.core.features import segment_features

        site = self.doc["site"]
        xyz = self.scene.xyz
        q = xyz[pts]
        q = q[np.isfinite(q).all(axis=1)]
        walls = walls_beside(self._site_walls(), site.get("wall_spans"), q)
        box = None
        if len(q):
            lo, hi = q.min(axis=0) - BOX_GROW_M, q.max(axis=0) + BOX_GROW_M
            box = self.scene.rgb[self.scene.in_box(lo, hi)]
        return _plain(segment_features(
            xyz[pts], self.scene.rgb[pts], floor_z=site["floor_z"], ceiling_z=site["ceiling_z"],
            walls=walls if len(walls) else None, pipes=pipes or None, mask_area_px=area_px, mask_bbox=bbox,
            box_colors=box))

    def _site_walls(self) -> np.ndarray:
        """(W, 4) wall planes of the block found at planning (unit normals, cloud frame)."""
        return np.asarray(self.doc["site"].get("walls") or np.zeros((0, 4)), float).reshape(-1, 4)

    def _walls_facing_room(self) -> np.ndarray:
        """(W, 4) the block's wall planes with their normals turned into the room (`assembly.facing_room`), found
        once per job."""
        from .assembly import facing_room

        if self._room_walls is None:
            self._room_walls = facing_room(self._site_walls(), self.scene.xyz)
        return self._room_walls

    def _site_planes(self) -> np.ndarray:
        """(P, 4) planes of the block's walls, floor and ceiling (unit normals, cloud frame)."""
        site = self.doc["site"]
        return np.vstack([self._site_walls(), [[0, 0, 1, -site["floor_z"]], [0, 0, 1, -site["ceiling_z"]]]])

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
        self._settle_instances()
        res = self._reason_and_verify()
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
            return self._stop(f"round limit {L.max_rounds} reached", self._settle_again())
        n_ops = self._plan_operations(res, crit)
        if n_ops == 0:
            if len(self.doc["views"]) >= self.view_budget:
                return self._stop(f"view budget spent ({self.view_budget} views) with targets still open",
                                  self._settle_again())
            return self._stop(f"no operation left to try: every open target used its N_max={L.n_max} operations",
                              self._settle_again())
        self.doc["phase"] = "views"
        self.progress(60 + 35 * min(1.0, rnd / L.max_rounds), f"round {rnd}: {n_ops} operations")

    def _reason_and_verify(self) -> ReasonResult:
        """The reasoner's result on the settled instances, after asking the VLM the verify questions it raises on
        views already rendered (up to three times as answers raise new ones); kept as doc["reason"]."""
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
        return res

    def _settle_again(self) -> dict:
        """Stopping with targets still open: the instances settled once more and reasoned on again for the results
        (a pass's late cuts, such as a run cut where its drop leaves it, open joins and splits its earlier steps
        make only on the next pass, and pieces standing proud of their run joined to it); the stop criteria on
        that state."""
        self._settle_instances()
        if self.loop.recut_by_geometry:
            self._proud_pipe_pieces()
        crit = self._criteria(self._reason_and_verify())
        self.trace("settle", "settled the instances once more before the results", round=self.doc["round"], **crit)
        return crit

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


def site_walls(xyz: np.ndarray, floor_z: float | None = None, ceiling_z: float | None = None, *, max_planes: int = 24,
               min_share: float = 0.02, dist_m: float = 0.03, low_share: float = 0.005, reach_m: float = 0.08,
               head_m: float = 0.2, apart_m: float = 1.0,
               face_m: tuple[float, float] = (0.08, 0.35)) -> list[list[float]]:
    """Vertical planes (a, b, c, d with a·x + b·y + c·z + d = 0, unit normal) holding ≥ min_share of the (N, 3)
    block points: the rooms' walls, found by repeated seeded RANSAC on a subsample (max_planes of them, floors and
    ceilings among them: a block of three rooms has ten wall faces). Given the floor and ceiling heights (metres), a
    plane holding only low_share..min_share is a wall too when its points reach within reach_m of the floor and
    head_m of the ceiling and it lies apart_m or more from every parallel wall found, or face_m apart from one (the
    other face of a wall between two rooms): a wall its windows leave few points on, where a row of cubicle fronts
    stands off the floor and a door leaf or pipes lie beside another wall. Any plane must reach up to the ceiling
    (`_reaches_ceiling`): a row of cubicle fronts below it holds over 2% of a small block's points."""
    from asbuilt.core.planes import ransac_plane

    pts = xyz[np.isfinite(xyz).all(axis=1)]
    if len(pts) > 40000:
        pts = pts[np.random.default_rng(0).choice(len(pts), 40000, replace=False)]
    n0 = len(pts)
    walls: list[list[float]] = []
    fewest = (low_share if floor_z is not None and ceiling_z is not None else min_share) * n0
    for k in range(max_planes):
        if len(pts) < max(50, fewest):
            break
        plane, inl = ransac_plane(pts, dist_m, seed=k)
        if len(inl) < fewest:
            break
        upright = abs(float(plane[2])) < 0.2 and _reaches_ceiling(pts[inl], floor_z, ceiling_z)
        if upright and (len(inl) >= min_share * n0
                        or _lone_wall(plane, pts[inl], walls, floor_z, ceiling_z, reach_m, head_m, apart_m, face_m)):
            walls.append([float(v) for v in plane])
        keep = np.ones(len(pts), bool)
        keep[inl] = False
        pts = pts[keep]
    return walls


def wall_spans(xyz: np.ndarray, walls: np.ndarray, floor_z: float, ceiling_z: float, *, dist_m: float = 0.03,
               band_m: float = 0.05) -> list[list[float]]:
    """Where each (W, 4) wall plane is scanned along its length: the 0.5th-99.5th percentiles (metres) of its
    (N, 3) block points within dist_m, band_m clear of the floor and ceiling and of the walls across it, along
    the plane's horizontal direction (`along_wall`); [None, None] (unbounded) for a plane with no such point. A
    row of cubicle fronts taken for a wall spans its room only, not the rooms beside it on the same line."""
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    mid = xyz[(xyz[:, 2] > floor_z + band_m) & (xyz[:, 2] < ceiling_z - band_m)]
    walls = np.asarray(walls, float).reshape(-1, 4)
    dist = np.abs(mid @ walls[:, :3].T + walls[:, 3])
    out = []
    for k, w in enumerate(walls):
        across = np.abs(walls[:, :3] @ w[:3]) < 0.9
        on = (dist[:, k] <= dist_m) & ~(dist[:, across] <= band_m).any(axis=1)
        u = mid[on] @ along_wall(w)
        out.append([float(v) for v in np.percentile(u, [0.5, 99.5])] if len(u) else [None, None])
    return out


def along_wall(wall: np.ndarray) -> np.ndarray:
    """(3,) unit horizontal direction in a vertical wall plane (a, b, c, d)."""
    u = np.cross(np.asarray(wall[:3], float), [0.0, 0.0, 1.0])
    return u / max(float(np.linalg.norm(u)), 1e-12)


def walls_beside(walls: np.ndarray, spans: list | None, pts: np.ndarray, margin_m: float = 0.3) -> np.ndarray:
    """The (W, 4) walls whose scanned span (`wall_spans`, grown by margin_m) overlaps the stretch of the (K, 3)
    points along them: the walls a segment could stand against or be set into."""
    walls = np.asarray(walls, float).reshape(-1, 4)
    if spans is None or len(spans) != len(walls) or not len(pts):
        return walls
    keep = []
    for w, (a, b) in zip(walls, spans):
        u = pts @ along_wall(w)
        keep.append(bool(u.max() >= (a if a is not None else -math.inf) - margin_m
                         and u.min() <= (b if b is not None else math.inf) + margin_m))
    return walls[np.asarray(keep, bool)]


def _reaches_ceiling(inliers: np.ndarray, floor_z: float | None, ceiling_z: float | None, *, band_m: float = 0.05,
                     head_m: float = 0.6, share: float = 0.05) -> bool:
    """Whether a vertical plane's (K, 3) metre inliers reach up to the ceiling as a wall's do: of those clear of the
    floor and ceiling by band_m, at least `share` lie within head_m of the ceiling (a wall's face 0.08-0.36 of them, a
    row of cubicle fronts or a door leaf standing below it 0.00-0.03). True when the heights are not known."""
    if floor_z is None or ceiling_z is None:
        return True
    z = inliers[:, 2]
    mid = z[(z > floor_z + band_m) & (z < ceiling_z - band_m)]
    return bool(len(mid)) and float((mid > ceiling_z - head_m).mean()) >= share


def _lone_wall(plane: np.ndarray, inliers: np.ndarray, walls: list[list[float]], floor_z, ceiling_z,
               reach_m: float, head_m: float, apart_m: float, face_m: tuple[float, float]) -> bool:
    """Whether a thinly scanned vertical plane (its (K, 3) inlier points, metres) is a wall: floor to ceiling
    (0.5th-99.5th height percentiles within reach_m of the floor, head_m of the ceiling), apart_m or more from every
    parallel wall plane found or face_m apart (a wall's two faces, one seen from each room; a door leaf sits a few
    centimetres off its wall)."""
    z_lo, z_hi = np.percentile(inliers[:, 2], [0.5, 99.5])
    if z_lo > floor_z + reach_m or z_hi < ceiling_z - head_m:
        return False
    n = np.asarray(plane[:3], float)
    for w in walls:
        m = np.asarray(w[:3], float)
        gap = abs(float(plane[3]) - float(w[3]) * float(np.sign(n @ m)))
        if abs(float(n @ m)) >= 0.98 and gap < apart_m and not (face_m[0] <= gap <= face_m[1]
                                                                and _fills_plane(inliers, n)):
            return False
    return True


def _fills_plane(inliers: np.ndarray, n: np.ndarray, *, cell_m: float = 0.25, share: float = 0.5) -> bool:
    """Whether a plane's (K, 3) metre inliers cover its outline as a wall's face does (share of the cell_m cells
    of their bounding rectangle in the plane hold a point), not as the pipes and fixtures along a wall do (lines
    and blobs that a plane happens to pass through)."""
    if np.linalg.norm(np.cross(n, [0.0, 0.0, 1.0])) < 1e-6:
        return False
    uv = np.c_[inliers @ along_wall(n), inliers[:, 2]]
    cells = np.floor((uv - uv.min(axis=0)) / cell_m).astype(int)
    shape = cells.max(axis=0) + 1
    return len(np.unique(cells[:, 0] * shape[1] + cells[:, 1])) >= share * int(shape[0]) * int(shape[1])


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
