"""How the loop turns doubt into views: the round's candidate operations (the reasoner's, ambiguous instances,
uncovered scan points), taken in turn by kind, and the camera each one asks for, moved off any wall between it and
its target."""

from __future__ import annotations

import math

import numpy as np

from asbuilt.core import cameras
from asbuilt.core.errors import AsbuiltError, InputError
from asbuilt.core.messages import Camera
from asbuilt.core.messages.reasoner import ReasonResult

from .lifting import principal_direction


def camera_dict(cam: Camera) -> dict:
    """A camera as the plain dict a job's document stores."""
    return {"width": cam.width, "height": cam.height, "K": [list(r) for r in cam.K],
            "world_to_camera": [list(r) for r in cam.world_to_camera]}


def camera_from(d: dict) -> Camera:
    """The camera a `camera_dict` describes."""
    return Camera(width=int(d["width"]), height=int(d["height"]), K=d["K"], world_to_camera=d["world_to_camera"])


class OperationPlanning:
    """The operation planning of a `SegmentJob` (it provides doc, loop, imap, scene, sim, trace, _enqueue,
    _cam_cloud and _occupancy)."""

    def _plan_operations(self, res: ReasonResult, crit: dict) -> int:
        """Turn the reasoner's operations, the ambiguous instances and the uncovered regions into views."""
        L = self.loop
        targets = self.doc["targets"]
        budget = self.view_budget - len(self.doc["views"])
        candidates: list[dict] = []
        covered_keys = set()
        for op in sorted(res.operations, key=lambda o: o.priority):
            candidates.append({"key": op.target_key, "op": op.model_dump(mode="json"), "source": "reasoner"})
            covered_keys.add(op.target_key)
        sizes = {i: len(self.imap.points_of(i)) for i in crit["ambiguous"]} if self.imap is not None else {}
        for inst_id in sorted(crit["ambiguous"], key=lambda i: -sizes.get(i, 0)):
            key = f"instance:{inst_id}"
            if key not in covered_keys:
                candidates.append({"key": key, "op": self._instance_op(inst_id, targets.get(key, {}).get("ops", 0)),
                                   "source": "ambiguity"})
        if crit["coverage"] < L.coverage_threshold:
            for gap in self._gaps():
                candidates.append({"key": gap["key"], "op": gap["op"], "source": "coverage"})
        candidates = self._interleave(candidates)
        n = 0
        chosen_targets: list[np.ndarray] = []
        for c in candidates:
            if n >= min(L.max_ops_per_round, budget):
                break
            t = targets.setdefault(c["key"], {"ops": 0, "history": []})
            if c["op"] is None:
                continue
            if t["ops"] >= L.n_max:
                if not t.get("capped"):
                    t["capped"] = True
                    self.trace("n_max", f"{c['key']}: {L.n_max} operations used; left for review", target_key=c["key"])
                continue
            if any(p["target_key"] == c["key"] for p in self.doc["pending"]):
                continue
            op = c["op"]
            here = np.asarray(op["target"], float)
            if any(np.linalg.norm(here - q) < L.op_merge_m for q in chosen_targets):
                self.trace("operation_skipped", f"{c['key']}: {op['kind']} target lies within {L.op_merge_m} m of "
                           "another operation of this round; that view covers it", target_key=c["key"])
                continue
            try:
                cam = self._camera_for(op, cameras)
            except AsbuiltError as exc:
                self.trace("operation_skipped", f"{c['key']}: {op['kind']} impossible ({exc.message})", target_key=c["key"])
                t["ops"] += 1
                continue
            t["ops"] += 1
            chosen_targets.append(here)
            t["history"].append({"round": self.doc["round"], "kind": op["kind"], "view": len(self.doc["views"]) + len(self.doc["pending"])})
            qs = [q.model_dump(mode="json") for q in res.questions
                  if q.after_operation == op.get("id") and q.id not in self.doc["verified"]]
            self._enqueue(op["kind"], cam, reason=op.get("reason", ""), target_key=c["key"], operation=op, questions=qs)
            self.trace("operation", f"{op['kind']} on {c['key']} ({c['source']}): {op.get('reason', '')} "
                       f"[{t['ops']}/{L.n_max}]", target_key=c["key"], operation=op, source=c["source"],
                       camera=self._cam_cloud(cam), count=t["ops"])
            n += 1
        return n

    def _interleave(self, candidates: list[dict]) -> list[dict]:
        """Candidates taken in turn from each kind of doubt (dangling pipe ends, truncated objects, ambiguous
        labels, uncovered scan points), so one kind cannot spend a round's whole budget; within the
        ambiguous-label kind, objects of the vocabulary's fixture categories come before walls, floors and
        ceilings; pans along a wall, floor or ceiling (a room's surfaces always reach past the frame) come
        after every other candidate."""
        assert self.imap is not None
        structure = {"wall", "floor", "ceiling", "unknown"}

        def kind(c: dict) -> int:
            k = str(c["key"])
            if k.startswith("end:"):
                return 0
            if k.startswith("gap:"):
                return 3
            op = c["op"] or {}
            return 1 if op.get("kind") == "pan" else 2

        def fixture_first(c: dict) -> int:
            inst = self.imap.instances.get(int((c["op"] or {}).get("instance_id", -1)))
            return 1 if inst is None or inst.label in structure else 0

        groups: list[list[dict]] = [[], [], [], []]
        surface_pans: list[dict] = []
        for c in candidates:
            k = kind(c)
            inst = self.imap.instances.get(int((c["op"] or {}).get("instance_id", -1)))
            on_surface = k == 1 and inst is not None and inst.label in ("wall", "floor", "ceiling")
            (surface_pans if on_surface else groups[k]).append(c)
        groups[2].sort(key=fixture_first)
        out: list[dict] = []
        while any(groups):
            for g in groups:
                if g:
                    out.append(g.pop(0))
        return out + surface_pans

    def _instance_op(self, inst_id: int, done: int) -> dict | None:
        """The next operation for an ambiguous instance: pan when truncated first, then focus / orbit ± / focus."""
        assert self.imap is not None
        idx = self.imap.points_of(inst_id)
        if len(idx) == 0:
            return None
        pts = self.scene.xyz[idx]
        c = pts.mean(axis=0)
        radius = float(max(0.15, np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)) / 2))
        inst = self.imap.instances[inst_id]
        truncated = any(e.truncated for e in inst.evidence)
        best_view = max(inst.evidence, key=lambda e: e.score * e.probability).view
        seq = (["pan"] if truncated else []) + ["focus", "orbit", "orbit", "focus", "orbit"]
        kind = seq[min(done, len(seq) - 1)]
        op = {"id": f"instance:{inst_id}:{done}", "kind": kind, "target_key": f"instance:{inst_id}",
              "instance_id": inst_id, "target": c.tolist(), "radius_m": radius, "view_id": best_view, "priority": 5,
              "reason": f"instance {inst_id} ({inst.label}) is ambiguous: mask score {inst.best_score:.2f}, "
                        f"label probability {inst.probability:.2f}"}
        if kind == "pan":
            d = principal_direction(pts)
            op.update(direction=d.tolist(), distance_m=radius)
            op["reason"] += "; its mask touches the frame, pan along its axis"
        elif kind == "orbit":
            op.update(angle_deg=35.0 if done % 2 else -35.0, direction=[0.0, 0.0, 1.0])
            op["reason"] += "; orbit around it to see past occluders"
        else:
            op["reason"] += "; focus on it for more pixels"
        return op

    def _gaps(self) -> list[dict]:
        """Clusters of uncovered block points (voxel connected components), largest first, as focus operations."""
        from scipy import ndimage

        assert self.imap is not None
        L = self.loop
        b = self.doc["block"]
        xyz = self.scene.xyz
        lo = np.asarray(b["min"])
        in_block = np.isfinite(xyz).all(axis=1) & np.all((xyz >= lo) & (xyz <= np.asarray(b["max"])), axis=1)
        recognised = np.zeros(self.imap.next_id + 1, bool)
        for inst in self.imap.instances.values():
            recognised[inst.id] = inst.label != "unknown"
        owner = self.imap.owner
        unc = in_block & ~((owner >= 0) & recognised[np.maximum(owner, 0)])
        pts = xyz[unc]
        if len(pts) < L.min_gap_points:
            return []
        vox = np.floor((pts - lo) / L.gap_voxel_m).astype(int)
        shape = vox.max(axis=0) + 1
        grid = np.zeros(shape, bool)
        grid[tuple(vox.T)] = True
        lab, n = ndimage.label(grid, structure=np.ones((3, 3, 3)))
        comp = lab[tuple(vox.T)]
        counts = np.bincount(comp, minlength=n + 1)
        out = []
        for k in np.argsort(-counts):
            if k == 0 or counts[k] < L.min_gap_points:
                continue
            p = pts[comp == k]
            c = p.mean(axis=0)
            key = "gap:" + ",".join(str(int(v)) for v in np.floor((c - lo) / (2 * L.gap_voxel_m)))
            t = self.doc["targets"].get(key, {})
            radius = float(max(0.2, np.linalg.norm(p.max(axis=0) - p.min(axis=0)) / 2))
            view = self._best_view_for(c)
            kinds = ["focus", "orbit", "orbit", "focus", "orbit"]
            done = t.get("ops", 0)
            kind = kinds[min(done, len(kinds) - 1)]
            op = {"id": f"{key}:{done}", "kind": kind, "target_key": key, "instance_id": -1, "target": c.tolist(),
                  "radius_m": radius, "view_id": view, "priority": 9,
                  "reason": f"{int(counts[k])} block points around {np.round(c, 2).tolist()} belong to no recognised entity"}
            if kind == "orbit":
                op.update(angle_deg=40.0 if done % 2 else -40.0, direction=[0.0, 0.0, 1.0])
            out.append({"key": key, "op": op})
            if len(out) >= 6:
                break
        return out

    def _best_view_for(self, point: np.ndarray) -> int | None:
        """The rendered view that sees `point` (cloud frame) closest to its image centre."""
        from .lifting import project_points

        best, best_d = None, math.inf
        for v in self.doc["views"]:
            cam = Camera(**v["camera_cloud"])
            uv, z = project_points(cam.K_array, cam.world_to_camera_array, np.asarray(point, float)[None])
            if not (np.isfinite(z[0]) and z[0] > 0):
                continue
            d = float(np.hypot(uv[0, 0] - cam.width / 2, uv[0, 1] - cam.height / 2)) / max(cam.width, cam.height)
            if d < 0.5 and d + 0.01 * z[0] < best_d:
                best, best_d = v["id"], d + 0.01 * z[0]
        return best

    def _camera_for(self, op: dict, cameras) -> Camera:
        """The splat-frame camera an operation (cloud-frame target, metres) asks for."""
        sim = self.sim
        views = {v["id"]: v for v in self.doc["views"]}
        base_id = op.get("view_id")
        if base_id is None or base_id not in views:
            base_id = self._best_view_for(np.asarray(op["target"], float))
        if base_id is None:
            base_id = self.doc["views"][0]["id"]
        base = camera_from(views[base_id]["camera"])
        target = sim.to_splat(np.asarray(op["target"], float)[None])[0]
        radius = float(op["radius_m"]) / sim.scale
        up = sim.rotation.T @ np.array([0.0, 0.0, 1.0])
        pixels = 0.35 * min(base.width, base.height)
        kind = op["kind"]
        if kind == "focus":
            return self._unblocked(cameras.focus(base, target, radius, pixels), op)
        if kind == "orbit":
            axis = op.get("direction") or [0.0, 0.0, 1.0]
            axis_s = sim.rotation.T @ np.asarray(axis, float)
            cam = cameras.focus(base, target, radius, pixels)
            return self._unblocked(cameras.orbit(cam, target, float(op.get("angle_deg") or 35.0), axis_s), op)
        if kind == "pan":
            d = np.asarray(op.get("direction") or [1.0, 0.0, 0.0], float)
            d_s = sim.rotation.T @ d
            dist = float(op.get("distance_m") or op["radius_m"]) / sim.scale
            return cameras.pan(base, d_s / np.linalg.norm(d_s), dist)
        del up
        raise InputError(f"unknown operation kind {kind!r}")

    def _unblocked(self, cam: Camera, op: dict) -> Camera:
        """`cam` (splat frame) when nothing of the scan stands between it and the operation's target, else the
        same camera moved to the nearest position that sees the target (`sightlines.clear_eye`); unchanged
        when there is none."""
        from .sightlines import Occupancy, clear_eye

        if self._occupancy is None:
            self._occupancy = Occupancy(self.scene.xyz)
        sim = self.sim
        eye = sim.to_cloud(cam.position[None])[0]
        target = np.asarray(op["target"], float)
        b = self.doc["block"]
        pad = np.array([0.5, 0.5, 0.5])
        lo, hi = np.asarray(b["min"]) - pad, np.asarray(b["max"]) + pad
        moved = clear_eye(self._occupancy, eye, target, float(op["radius_m"]) + 0.1, lo, hi)
        if moved is None or np.allclose(moved, eye):
            return cam
        eye_s = sim.to_splat(moved[None])[0]
        target_s = sim.to_splat(target[None])[0]
        fov = math.degrees(2.0 * math.atan(0.5 * cam.width / float(cam.K_array[0, 0])))
        up = sim.rotation.T @ np.array([0.0, 0.0, 1.0])
        return cameras.look_at(eye_s, target_s, up=up, width=cam.width, height=cam.height, fov_deg=fov,
                               background=cam.background)
