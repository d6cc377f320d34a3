"""Classical segmenter: object regions from depth breaks, normal creases and colour edges, merged and scored.

Pipeline for one (H, W) view:
1. Edge evidence on every 4-neighbour pixel pair (p, p+1), each the change across the pair beyond what the
   slopes on its two sides predict (so planes, gradients and smoothly curved surfaces carry none): a
   relative depth break (inverse depth, affine on a plane), a crease (normal turn, degrees; concave ones
   only when convex_creases is off; also grooves, the dip of the normals where a joint narrower than a
   pixel parts two coplanar panels) and a colour edge (CIELAB delta E of the median-filtered image, plus
   a blurred comparison further out for textured or wide transitions such as door frames).
2. Pairs over a threshold cut the pixel grid; the cut bands are widened by seal_px; 4-connected
   components of uncut pixels seed regions, split where erosion parts one into large cores (two regions
   meeting through a gap in an edge).
3. Seeds grow into the cut bands pixel by pixel, preferring the most similar neighbour (depth, normal,
   colour); band leftovers at least 3 px thick become regions of their own (thin objects).
4. Neighbouring regions whose shared boundary is mostly free of depth breaks, creases and colour edges
   merge; coplanar, similarly coloured regions split by nearer occluders merge; touching look-alike
   fragments in front of the same region join when together they form one elongated run (a pipe);
   fragments forming one solid island inside a large region join (a window's panes, mullion and sill).
5. Compact patches whose colour departs from their large region's smooth colour field (a robust
   quadratic in image position) are carved out (flush light panels, grilles) and grown by a watershed
   on the boundary evidence to the outline around them (a luminaire's frame); tiny regions are absorbed
   by their neighbours, or dropped when a depth break isolates them; shards (small regions touching
   other small regions, a textured frame broken up) go to their most similar neighbours.
6. Each mask's score: 0.6 · boundary evidence (share of its contour, image border excluded, on strong
   depth, normal or colour edges or against invalid pixels) + 0.4 · solidity (area over convex hull
   area, hull pixels covered by nearer surfaces counting as the mask's own).

The joins and splits that infer objects (grooves, necks, islands, grown patches, shards) are left out for
views asking for granularity "parts"."""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from ..protocol import Segmentation
from ..views import View

_EPS = 1e-9
_RUN_PASSES = 4
"""Passes over the adjacency when joining run fragments: a chain of short pieces joins one by one."""
_GROOVE_CURVE = 0.3
"""A groove pixel's normal also turns from the normals 2 px away by this share of crease_deg: the dip of
a smeared joint, not the flat middle of a thin face (a box's top seen edge-on)."""
_ISLAND_GAP = 0.15
"""Island fragments this share of their own size (square root of the area) apart still belong together."""
_ISLAND_MAX_RATIO = 3.0
"""An island elongated beyond this major over minor axis is a run (a pipe), not one object's parts."""
_GROW_BACKGROUND = 0.25
"""Patch growth: pixels departing from the region's colour field by under this share of the patch's own
departure, and clear of the patch, are background markers of the watershed."""
_GROW_CLEAR = 0.35
"""Patch growth: background markers keep this share of the patch size (square root of its area) away."""
_GROW_SOLIDITY = 0.8
"""Patch growth is kept only when the grown patch stays this solid (area over convex hull area)."""
_GROW_COLOUR = 0.3
"""Patch growth: weight of colour edges in the watershed's evidence against depth breaks and creases."""


class ClassicalSegmenter:
    """Object-level regions of a rendered view from its colour, expected depth and normals; no weights."""

    name = "classical"

    def __init__(
        self,
        *,
        depth_break: float = 0.04,
        crease_deg: float = 25.0,
        colour_delta_e: float = 9.0,
        min_area_frac: float = 0.0005,
        max_masks: int = 200,
        depth_span_px: int = 2,
        normal_span_px: int = 3,
        seal_px: int = 1,
        convex_creases: bool = True,
        wide_span_px: int = 3,
        wide_factor: float = 1.0,
        merge_strong_frac: float = 0.3,
        patch_delta_e: float = 5.0,
        max_patches: int = 48,
        min_run_ratio: float = 4.0,
        run_step_frac: float = 0.35,
        groove_span_px: int = 6,
        neck_px: int = 2,
        neck_min_px: int = 300,
        patch_grow: bool = True,
        island_solidity: float = 0.6,
        shard_factor: float = 10.0,
    ) -> None:
        """depth_break: relative depth jump that separates surfaces; crease_deg: normal change across a
        pixel pair that marks a crease; colour_delta_e: CIELAB difference of a colour edge; min_area_frac:
        smallest mask as a share of the image; max_masks: most masks returned (largest kept).
        depth_span_px / normal_span_px: half-distance of the samples compared across a pair; seal_px: cut
        bands are widened by this many pixels so that gaps in an edge do not join two regions;
        convex_creases: convex creases (a box's edges, the corners of partition panels) cut too, not only
        concave ones; wide_span_px / wide_factor: a second, blurred colour comparison this far out, its
        difference divided by wide_factor, catches wide or textured colour transitions;
        merge_strong_frac: neighbours whose shared boundary has less than this share of strong pairs merge;
        patch_delta_e: a compact patch inside a large region that departs from the region's smooth colour
        field by this CIELAB difference (a light panel flush with the ceiling, a grille on a wall) becomes a
        region of its own even without a crisp edge, depth step or crease (0 turns this off); max_patches:
        most patch candidates examined per view (largest first); min_run_ratio: touching look-alike fragments
        in front of one region join into a thin run (a pipe) when their union's major over minor axis is at
        least this (0 turns this off); run_step_frac: largest share of their shared boundary with a depth step;
        groove_span_px: a pixel whose normal turns away from the normals this far off on both sides (a joint
        between coplanar panels) cuts like a crease (0 turns this off); neck_px / neck_min_px: a seed region
        that erosion by neck_px parts into cores of at least neck_min_px each is split at the neck (0 turns
        this off); patch_grow: carved patches grow, by a watershed on the boundary evidence, up to the
        outline around them (a luminaire's frame); island_solidity: fragments that together form a solid
        island inside one large region (a window's panes, mullions and sill) join (0 turns this off);
        shard_factor: regions under this many times the smallest mask that touch two or more such regions
        (a textured frame broken into pieces) are given to their most similar neighbours (0 turns this off)."""
        if not (0 < depth_break < 1):
            raise ValueError("depth_break must be in (0, 1)")
        if not (0 < crease_deg < 90):
            raise ValueError("crease_deg must be in (0, 90)")
        if colour_delta_e <= 0:
            raise ValueError("colour_delta_e must be positive")
        if not (0 <= min_area_frac < 0.5):
            raise ValueError("min_area_frac must be in [0, 0.5)")
        if max_masks < 1:
            raise ValueError("max_masks must be at least 1")
        if patch_delta_e < 0 or min_run_ratio < 0:
            raise ValueError("patch_delta_e and min_run_ratio must be >= 0 (0 turns the step off)")
        if groove_span_px < 0 or neck_px < 0 or neck_min_px < 1:
            raise ValueError("groove_span_px and neck_px must be >= 0 and neck_min_px >= 1")
        if not (0 <= island_solidity <= 1) or shard_factor < 0:
            raise ValueError("island_solidity must be in [0, 1] and shard_factor >= 0 (0 turns the step off)")
        self.depth_break = float(depth_break)
        self.crease_deg = float(crease_deg)
        self.colour_delta_e = float(colour_delta_e)
        self.min_area_frac = float(min_area_frac)
        self.max_masks = int(max_masks)
        self.depth_span = int(depth_span_px)
        self.normal_span = int(normal_span_px)
        self.groove_span = int(groove_span_px)
        self.neck_px = int(neck_px)
        self.neck_min = int(neck_min_px)
        self.patch_grow = bool(patch_grow)
        self.island_solidity = float(island_solidity)
        self.shard_factor = float(shard_factor)
        self.seal_px = int(seal_px)
        self.convex_creases = bool(convex_creases)
        self.wide_span = int(wide_span_px)
        self.wide_factor = float(wide_factor)
        self.merge_strong_frac = float(merge_strong_frac)
        self.patch_delta_e = float(patch_delta_e)
        self.max_patches = int(max_patches)
        self.min_run_ratio = float(min_run_ratio)
        self.run_step_frac = float(run_step_frac)

    def _span(self) -> int:
        """Largest pixel offset any cue reads at, divided by three (the features' padding)."""
        return max(self.depth_span, self.normal_span, self.wide_span, (self.groove_span + 2) // 3)

    # ------------------------------------------------------------------ public

    def segment(self, view: View) -> Segmentation:
        """Non-overlapping masks (M, H, W) over valid pixels, largest first, with scores (M,) in 0..1."""
        labels, scores = self.label_map(view)
        m = int(labels.max())
        if m == 0:
            return Segmentation(np.zeros((0, view.height, view.width), bool), np.zeros(0, np.float32))
        masks = labels[None, :, :] == np.arange(1, m + 1, dtype=np.int32)[:, None, None]
        return Segmentation(masks, scores)

    def label_map(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        """Label map (H, W) int32 (0 = no mask, 1..M by decreasing area) and scores (M,) float32.

        With view.granularity "parts" the inferred joins and splits (joints, necks, islands, shards, grown
        patches) are left out."""
        objects = view.granularity != "parts"
        f = _Features.build(view, self._span())
        pairs = [self._pair_evidence(f, axis, grooves=objects) for axis in (1, 0)]
        h, w = f.valid.shape
        min_area = max(16, int(round(self.min_area_frac * h * w)))

        labels = self._seeds(f.valid, pairs, necks=objects)
        labels = self._grow(f, labels, strict=True)
        labels = self._band_regions(f, labels, min_area)
        labels = self._grow(f, labels, strict=False)
        for _ in range(2):
            labels = self._merge(f, labels, pairs)
        islands = objects and self.island_solidity > 0
        if islands:
            labels = self._join_islands(labels, min_area)
        if self.patch_delta_e > 0:
            labels = self._carve_patches(f, labels, min_area, pairs, grow=objects and self.patch_grow)
        labels = self._absorb_tiny(f, labels, pairs, min_area)
        if objects and self.shard_factor > 0:
            labels = self._absorb_shards(f, labels, min_area)
        if islands:
            labels = self._join_islands(labels, min_area)
        labels = _relabel_by_area(labels, self.max_masks)
        scores = self._scores(f, labels, pairs)
        return labels, scores

    def score_labels(self, view: View, labels: np.ndarray) -> np.ndarray:
        """Scores (M,) of the masks of any label map (H, W) int (0 = none, 1..M) on `view`, as segment() does."""
        labels = np.asarray(labels, dtype=np.int32)
        if labels.shape != (view.height, view.width):
            raise ValueError(f"labels must be {(view.height, view.width)}, got {labels.shape}")
        f = _Features.build(view, self._span())
        pairs = [self._pair_evidence(f, axis, grooves=view.granularity != "parts") for axis in (1, 0)]
        return self._scores(f, np.where(view.valid, labels, 0), pairs)

    # ----------------------------------------------------------- edge evidence

    def _pair_evidence(self, f: "_Features", axis: int, *, grooves: bool = True) -> dict[str, np.ndarray]:
        """Per pixel pair along `axis` (pairs (p, p+1)): depth break (relative), crease (deg; grooves
        included unless told not to), colour dE, signed log-depth step q-side minus p-side, and whether
        both pixels are valid."""
        n = f.valid.shape[axis] - 1
        vp, vq = _pair(f.valid, axis, 0, 1, n)
        both = vp & vq
        out: dict[str, np.ndarray] = {"both": both}
        if f.w is not None:
            s = self.depth_span
            wa, wb, wc, wd = (_shift(f.w_pad, axis, off, n, f.pad) for off in (-3 * s, -s, 1 + s, 1 + 3 * s))
            va, vb, vc, vd = (_shift(f.v_pad, axis, off, n, f.pad) for off in (-3 * s, -s, 1 + s, 1 + 3 * s))
            step = wc - wb
            left = (wb - wa) / (2 * s)
            right = (wd - wc) / (2 * s)
            span = 2 * s + 1
            resid = _outside(step, span * left, span * right)
            full = va & vb & vc & vd
            near_ok = vb & vc
            wp, wq = _pair(f.w, axis, 0, 1, n)
            plain = np.abs(wq - wp) / np.maximum(np.maximum(wp, wq), _EPS)
            rel = np.where(full, resid, np.abs(step)) / np.maximum(np.maximum(wb, wc), _EPS)
            rel = np.where(near_ok, rel, plain)
            out["depth"] = np.where(both, rel, np.inf).astype(np.float32)
            lz_b = np.log(np.maximum(np.where(near_ok, wb, wp), _EPS))
            lz_c = np.log(np.maximum(np.where(near_ok, wc, wq), _EPS))
            out["step"] = np.where(both, lz_b - lz_c, 0.0).astype(np.float32)
        if f.n is not None:
            crease = self._creases(f, axis, n, both)
            if grooves and self.groove_span > 0:
                crease = np.maximum(crease, self._grooves(f, axis, n, both))
            out["crease"] = crease
        ca, cb, cc, cd = (_shift(f.lab_pad, axis, off, n, f.pad) for off in (-3, -1, 2, 4))
        colour = _outside(cc - cb, 1.5 * (cb - ca), 1.5 * (cd - cc))
        crisp = np.sqrt((colour**2).sum(-1))
        ws = self.wide_span
        wa, wb, wc, wd = (_shift(f.lab_wide_pad, axis, off, n, f.pad) for off in (-3 * ws, -ws, 1 + ws, 1 + 3 * ws))
        k = (2 * ws + 1) / (2 * ws)
        wide = np.sqrt((_outside(wc - wb, k * (wb - wa), k * (wd - wc)) ** 2).sum(-1)) / self.wide_factor
        out["colour"] = np.maximum(crisp, wide).astype(np.float32)
        return out

    def _creases(self, f: "_Features", axis: int, n: int, both: np.ndarray) -> np.ndarray:
        """Concave crease strength (degrees) per pair: the normal turn between p - s and q + s in excess
        of the turn on either side; 0 for convex edges (a box's own edges), which do not part objects."""
        s = self.normal_span
        nb = _shift(f.n_pad, axis, -s, n, f.pad)
        nc = _shift(f.n_pad, axis, 1 + s, n, f.pad)
        cos_mid = np.einsum("hwc,hwc->hw", nb, nc)
        vb = _shift(f.v_pad, axis, -s, n, f.pad)
        vc = _shift(f.v_pad, axis, 1 + s, n, f.pad)
        cand = both & vb & vc & (cos_mid < np.cos(np.radians(self.crease_deg)))
        crease = np.zeros(cand.shape, np.float32)
        rows, cols = np.nonzero(cand)
        if rows.size == 0:
            return crease
        size = f.valid.shape[axis]
        p, other = (cols, rows) if axis == 1 else (rows, cols)

        def at(arr: np.ndarray, off: int) -> np.ndarray:
            q = np.clip(p + off, 0, size - 1)
            return arr[other, q] if axis == 1 else arr[q, other]

        na, nd = at(f.n, -3 * s), at(f.n, 1 + 3 * s)
        va, vd = at(f.valid, -3 * s), at(f.valid, 1 + 3 * s)
        n_b, n_c = at(f.n, -s), at(f.n, 1 + s)
        mid = np.degrees(np.arccos(np.clip(cos_mid[rows, cols], -1.0, 1.0)))
        side = np.maximum(np.where(va, _angle(na, n_b), 0.0), np.where(vd, _angle(n_c, nd), 0.0))
        strength = mid - side
        if f.points is not None and not self.convex_creases:
            gap = at(f.points, 1 + s) - at(f.points, -s)
            concave = np.einsum("kc,kc->k", gap, n_b - n_c) > 0
            strength = np.where(concave, strength, 0.0)
        crease[rows, cols] = strength
        return crease

    def _grooves(self, f: "_Features", axis: int, n: int, both: np.ndarray) -> np.ndarray:
        """Groove strength (degrees) per pair: how far a pixel's normal turns away from both samples
        groove_span px off on either side beyond their turn from each other (the side faces of a joint
        narrower than a pixel, smeared by the render into a dip of the normals); a pair takes the stronger
        of its two pixels and cuts like a crease."""
        s = self.groove_span
        size = f.valid.shape[axis]
        pad = f.pad

        def at(off: int) -> tuple[np.ndarray, np.ndarray]:
            sl = [slice(pad, f.n_pad.shape[0] - pad), slice(pad, f.n_pad.shape[1] - pad)]
            sl[axis] = slice(pad + off, pad + off + size)
            return f.n_pad[tuple(sl)], f.v_pad[tuple(sl)]
        n0, v0 = at(0)
        nl, vl = at(-s)
        nr, vr = at(s)
        dev = np.minimum(_angle(n0, nl), _angle(n0, nr)) - _angle(nl, nr)
        cl, _ = at(-2)
        cr, _ = at(2)
        curved = np.minimum(_angle(n0, cl), _angle(n0, cr)) > _GROOVE_CURVE * self.crease_deg
        g = np.where(v0 & vl & vr & curved, dev, 0.0).astype(np.float32)
        gp, gq = _pair(g, axis, 0, 1, n)
        return np.where(both, np.maximum(gp, gq), 0.0).astype(np.float32)

    def _cuts(self, e: dict[str, np.ndarray], colour: bool = True) -> np.ndarray:
        """Pairs cut by any cue (colour included unless told not to); pairs with an invalid pixel are cut."""
        cut = ~e["both"] | (e["colour"] > self.colour_delta_e) if colour else ~e["both"]
        if "depth" in e:
            cut |= e["depth"] > self.depth_break
        if "crease" in e:
            cut |= e["crease"] > self.crease_deg
        return cut

    def _strong(self, e: dict[str, np.ndarray]) -> np.ndarray:
        """Pairs whose evidence is a strong boundary (for scoring); invalid neighbours count as strong."""
        return self._cuts(e)

    # --------------------------------------------------------------- regions

    def _seeds(self, valid: np.ndarray, pairs: list[dict[str, np.ndarray]], *, necks: bool = True) -> np.ndarray:
        """4-connected components of uncut pixels; cut bands are widened by seal_px, since texture and
        noise leave gaps in edges through which two regions would join; with necks, a component that is
        two regions meeting through a wider gap is split there (_split_necks)."""
        boundary = _mark(valid.shape, [self._cuts(e) for e in pairs])
        if self.seal_px > 0:
            k = 2 * self.seal_px + 1
            boundary = cv2.dilate(boundary.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        interior = (valid & ~boundary).astype(np.uint8)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(interior, connectivity=4, ltype=cv2.CV_32S)
        if necks and self.neck_px > 0:
            labels, count = self._split_necks(interior, labels, count)
            stats = np.zeros((count, 5), np.int64)
            stats[:, cv2.CC_STAT_AREA] = np.bincount(labels.reshape(-1), minlength=count)
        keep = stats[:, cv2.CC_STAT_AREA] >= 6
        keep[0] = False
        remap = np.zeros(count, np.int32)
        remap[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
        return remap[labels]

    def _split_necks(self, interior: np.ndarray, labels: np.ndarray, count: int) -> tuple[np.ndarray, int]:
        """Components (labels 1..count-1) that erosion by neck_px parts into two or more cores of at least
        neck_min px each: gaps in a cut band (a joint whose edge fades for a pixel or two) leave a narrow
        neck between two objects. Such a component becomes its cores; its other pixels are left unlabelled
        for the growth. Returns the labels and the new label count."""
        k = 2 * self.neck_px + 1
        core = cv2.erode(interior, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
        n_core, core_lab, core_stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4, ltype=cv2.CV_32S)
        big = core_stats[:, cv2.CC_STAT_AREA] >= self.neck_min
        big[0] = False
        if big.sum() < 2:
            return labels, count
        owner = np.zeros(n_core, np.int64)
        inside = core_lab > 0
        owner[core_lab[inside]] = labels[inside]
        cores_per = np.bincount(owner[big], minlength=count)
        split = cores_per >= 2
        split[0] = False
        if not split.any():
            return labels, count
        cut = big & split[owner]
        remap = np.zeros(n_core, np.int32)
        remap[cut] = count + np.arange(int(cut.sum()), dtype=np.int32)
        out = np.where(split[labels], remap[core_lab], labels).astype(np.int32)
        return out, count + int(cut.sum())

    def _grow(self, f: "_Features", labels: np.ndarray, *, strict: bool) -> np.ndarray:
        """Give unlabelled valid pixels the label of their most similar labelled 4-neighbour, in passes."""
        h, w = labels.shape
        flat = labels.reshape(-1).copy()
        todo = np.flatnonzero(f.valid.reshape(-1) & (flat == 0))
        if todo.size == 0:
            return labels
        rows, cols = np.divmod(todo, w)
        nbr = np.stack([todo - 1, todo + 1, todo - w, todo + w], 1)
        inside = np.stack([cols > 0, cols < w - 1, rows > 0, rows < h - 1], 1)
        nbr = np.where(inside, nbr, todo[:, None])
        cost = self._pixel_cost(f, todo, nbr)
        cost = np.where(inside, cost, np.inf)
        limit = 1.0 if strict else np.inf
        for _ in range(64 if not strict else 12):
            nl = flat[nbr]
            c = np.where(nl > 0, cost, np.inf)
            best = c.argmin(1)
            bc = c[np.arange(todo.size), best]
            pending = flat[todo] == 0
            take = pending & (bc < limit) if strict else pending & np.isfinite(bc)
            if not take.any():
                break
            flat[todo[take]] = nl[np.arange(todo.size), best][take]
        return flat.reshape(h, w)

    def _pixel_cost(self, f: "_Features", idx: np.ndarray, nbr: np.ndarray) -> np.ndarray:
        """Dissimilarity (N, 4) of pixels `idx` to their neighbours, in units of the cut thresholds."""
        lab = f.lab.reshape(-1, 3)
        cost = np.sqrt(((lab[nbr] - lab[idx][:, None]) ** 2).sum(-1)) / self.colour_delta_e
        valid = f.valid.reshape(-1)
        if f.w is not None:
            wf = f.w.reshape(-1)
            a, b = wf[idx][:, None], wf[nbr]
            cost = cost + np.abs(a - b) / np.maximum(np.maximum(a, b), _EPS) / self.depth_break
        if f.n is not None:
            nf = f.n.reshape(-1, 3)
            cos = np.clip((nf[nbr] * nf[idx][:, None]).sum(-1), -1.0, 1.0)
            cost = cost + np.degrees(np.arccos(cos)) / self.crease_deg
        return np.where(valid[nbr], cost, np.inf)

    def _band_regions(self, f: "_Features", labels: np.ndarray, min_area: int) -> np.ndarray:
        """Leftovers of the strict growth that are at least 3 px thick and big enough seed regions of their
        own (thin objects eaten by cut bands); thinner leftovers are left to the relaxed growth."""
        rest = (f.valid & (labels == 0)).astype(np.uint8)
        core = cv2.erode(rest, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
        count, comp, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4, ltype=cv2.CV_32S)
        if count <= 1:
            return labels
        keep = stats[:, cv2.CC_STAT_AREA] >= max(4, min_area // 4)
        keep[0] = False
        if not keep.any():
            return labels
        base = int(labels.max())
        remap = np.zeros(count, np.int32)
        remap[keep] = base + np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
        new = remap[comp]
        return np.where(new > 0, new, labels)

    def _merge(self, f: "_Features", labels: np.ndarray, pairs: list[dict[str, np.ndarray]]) -> np.ndarray:
        """Merge neighbours with weak shared boundaries, and coplanar look-alikes split by a nearer occluder
        (occluders that touch each other, such as the faces of one box, count as one)."""
        r = int(labels.max())
        if r < 2:
            return labels
        rag = _Rag.build(labels, pairs, self)
        stats = _RegionStats.build(f, labels, r, self.depth_break)
        parent = np.arange(r + 1)

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        colour_ok = lambda a, b: np.linalg.norm(stats.lab[a] - stats.lab[b]) < 1.5 * self.colour_delta_e  # noqa: E731
        order = np.argsort(rag.strong_frac)
        for k in order:
            a, b = int(rag.a[k]), int(rag.b[k])
            weak = rag.strong_frac[k] < self.merge_strong_frac and rag.mean_colour[k] < 0.8 * self.colour_delta_e
            if weak and colour_ok(a, b):
                parent[find(a)] = find(b)
        if f.w is not None and stats.planar is not None:
            front = rag.front_of()
            group = {c: c for c in front}

            def top(c: int) -> int:
                while group[c] != c:
                    c = group[c]
                return c

            for a, b in zip(rag.a, rag.b):
                if int(a) in group and int(b) in group:
                    group[top(int(a))] = top(int(b))
            grouped: dict[int, list[int]] = {}
            for c, behind in front.items():
                grouped.setdefault(top(c), []).extend(x for x in behind if x not in group)
            for c, behind in grouped.items():
                behind = [x for x in behind if stats.planar[x]]
                for i in range(len(behind)):
                    for j in range(i + 1, len(behind)):
                        a, b = behind[i], behind[j]
                        if find(a) != find(b) and colour_ok(a, b) and stats.coplanar(a, b, self.depth_break):
                            parent[find(a)] = find(b)
            if self.min_run_ratio > 0:
                self._join_runs(labels, rag, front, parent, find, colour_ok)
        roots = np.array([find(i) for i in range(r + 1)])
        roots[0] = 0
        return roots[labels].astype(np.int32)

    def _join_islands(self, labels: np.ndarray, min_area: int) -> np.ndarray:
        """Fragments that together form one island inside a large region P (a window's panes, mullion and
        sill in a wall) become one region: fragments touching only P, the image border, tiny regions or
        each other, lying within a small gap of one another, whose convex hull (P's pixels inside it
        included) they cover by at least island_solidity, that is compact (major over minor axis at most
        _ISLAND_MAX_RATIO) and under a quarter of P."""
        r = int(labels.max())
        if r < 3:
            return labels
        h, w = labels.shape
        area = np.bincount(labels.reshape(-1), minlength=r + 1)
        nbr = _neighbours(labels)
        out = labels.copy()
        for p in range(1, r + 1):
            if area[p] < 10 * min_area or p not in nbr:
                continue
            group = _island_fragments(nbr, area, p, min_area)
            if len(group) < 2:
                continue
            for comp in _near_groups(labels, group, area):
                union = np.isin(labels, comp)
                contours, _ = cv2.findContours(union.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                hull = np.zeros((h, w), np.uint8)
                cv2.fillConvexPoly(hull, cv2.convexHull(np.concatenate(contours)), 1)
                whole = hull.astype(bool) & (union | (labels == p))
                if whole.sum() > 0.25 * area[p] or union.sum() < self.island_solidity * whole.sum():
                    continue
                yy, xx = np.nonzero(whole)
                ev = np.linalg.eigvalsh(np.cov(np.stack([xx, yy]).astype(np.float64)))
                if np.sqrt(ev[1] / max(ev[0], 1e-6)) <= _ISLAND_MAX_RATIO:
                    out[whole] = min(comp)
        return out

    def _join_runs(self, labels, rag: "_Rag", front, parent, find, colour_ok) -> None:
        """Join touching fragments of one thin run (a pipe, a conduit, a rail): both stand in front of the
        same region, look alike, meet without a depth break, and together stay elongated (major over minor
        axis at least min_run_ratio) along a shared axis."""
        r1 = int(labels.max()) + 1
        sub = labels[::2, ::2]
        yy, xx = np.nonzero(sub)
        lbl = sub[yy, xx]
        xf, yf = 2.0 * xx, 2.0 * yy
        mom = np.stack([np.bincount(lbl, weights=t, minlength=r1)
                        for t in (np.ones_like(xf), xf, yf, xf * xf, xf * yf, yf * yf)], 1)
        acc = {}

        def moments(root: int) -> np.ndarray:
            return acc.get(root, mom[root])

        def shape(m: np.ndarray) -> tuple[float, np.ndarray]:
            n = max(m[0], 1.0)
            cx, cy = m[1] / n, m[2] / n
            c = np.array([[m[3] / n - cx * cx, m[4] / n - cx * cy], [m[4] / n - cx * cy, m[5] / n - cy * cy]])
            ev, evec = np.linalg.eigh(c)
            return float(np.sqrt(max(ev[1], 0.0) / max(ev[0], 1e-6))), evec[:, 1]

        behind_of = {c: set(b) for c, b in front.items()}

        order = np.argsort(-rag.length)
        for _ in range(_RUN_PASSES):
            joined = False
            for k in order:
                a, b = int(rag.a[k]), int(rag.b[k])
                if a not in behind_of or b not in behind_of or not (behind_of[a] & behind_of[b]):
                    continue
                if rag.a_front[k] + rag.b_front[k] > self.run_step_frac or not colour_ok(a, b):
                    continue
                ra, rb = find(a), find(b)
                if ra == rb:
                    continue
                ma, mb = moments(ra), moments(rb)
                ratio, axis = shape(ma + mb)
                if ratio < self.min_run_ratio:
                    continue
                ok = True
                for m in (ma, mb):
                    rr, ax = shape(m)
                    if rr >= 2.0 and abs(float(ax @ axis)) < np.cos(np.radians(20.0)):
                        ok = False
                if ok:
                    parent[ra] = rb
                    acc[rb] = ma + mb
                    joined = True
            if not joined:
                break

    def _carve_patches(self, f: "_Features", labels: np.ndarray, min_area: int,
                       pairs: list[dict[str, np.ndarray]], *, grow: bool) -> np.ndarray:
        """Carve compact patches out of large regions where the colour departs from the region's own smooth
        field (a robust quadratic in image position per CIELAB channel): cores over patch_delta_e grow to
        the connected pixels departing the same way by over half the core's mean departure, holes filled;
        thin residue (texture lines) is ignored; with grow, a patch then grows out to the outline around
        it (_grow_patch)."""
        r = int(labels.max())
        area = np.bincount(labels.reshape(-1), minlength=r + 1)
        big = area >= 10 * min_area
        big[0] = False
        if not big.any():
            return labels
        h, w = labels.shape
        vec = _colour_residual(f, labels, big)
        res = np.sqrt((vec**2).sum(-1))
        inside = big[labels] & f.valid
        edge = np.zeros((h, w), bool)
        edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
        edge[:, :-1] |= labels[:, 1:] != labels[:, :-1]
        edge[1:] |= labels[1:] != labels[:-1]
        edge[:-1] |= labels[1:] != labels[:-1]
        ok = inside & ~edge
        k3 = np.ones((3, 3), np.uint8)
        core = cv2.morphologyEx((ok & (res > self.patch_delta_e)).astype(np.uint8), cv2.MORPH_OPEN, k3)
        core = cv2.morphologyEx(core, cv2.MORPH_CLOSE, k3).astype(bool) & ok
        count, comp, stats, _ = cv2.connectedComponentsWithStats(core.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
        out = labels.copy()
        nxt = r + 1
        elev = None
        sizes = stats[:, cv2.CC_STAT_AREA].copy()
        sizes[0] = 0
        for c in np.argsort(-sizes)[:self.max_patches]:
            x, y, bw, bh, n = stats[c]
            if n < max(4, min_area // 4):
                break
            m = max(4, int(np.sqrt(n)))
            y0, y1, x0, x1 = max(0, y - m), min(h, y + bh + m), max(0, x - m), min(w, x + bw + m)
            seed = comp[y0:y1, x0:x1] == c
            lab_win = labels[y0:y1, x0:x1]
            parent = int(np.bincount(lab_win[seed]).argmax())
            d = vec[y0:y1, x0:x1][seed].mean(0)
            strength = float(np.linalg.norm(d))
            if strength < 0.8 * self.patch_delta_e:
                continue
            along = vec[y0:y1, x0:x1] @ (d / strength)
            cand = (along > 0.5 * strength) & ok[y0:y1, x0:x1] & (lab_win == parent) & (out[y0:y1, x0:x1] == parent)
            cand = cv2.morphologyEx(cand.astype(np.uint8), cv2.MORPH_CLOSE, k3).astype(bool) & (lab_win == parent)
            cl, _ = ndimage.label(cand | seed)
            hit = np.unique(cl[seed & (cl > 0)])
            filled = ndimage.binary_fill_holes(np.isin(cl, hit)) & (lab_win == parent) & (out[y0:y1, x0:x1] == parent)
            k = int(filled.sum())
            if k < min_area or k > 0.45 * area[parent]:
                continue
            thick = cv2.erode(filled.astype(np.uint8), k3, borderType=cv2.BORDER_CONSTANT, borderValue=0).sum()
            if thick < 0.35 * k:
                continue
            k5 = np.ones((5, 5), np.uint8)
            inner = filled & ~cv2.erode(filled.astype(np.uint8), k5, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
            outer = cv2.dilate(filled.astype(np.uint8), k5).astype(bool) & ~filled & (lab_win == parent) & ok[y0:y1, x0:x1]
            if not outer.any() or along[inner].mean() - along[outer].mean() < max(0.4 * strength, 0.5 * self.patch_delta_e):
                continue
            if grow:
                if elev is None:
                    elev = self._evidence_image(pairs, labels.shape)
                mm = max(m, bw, bh)
                box = (max(0, y - mm), min(h, y + bh + mm), max(0, x - mm), min(w, x + bw + mm))
                grown = self._grow_patch(f, labels, out, vec, elev, box, (y0, x0), filled, parent, d)
                if grown is not None and grown.sum() <= 0.45 * area[parent]:
                    out[box[0]:box[1], box[2]:box[3]][grown] = nxt
                    nxt += 1
                    continue
            out[y0:y1, x0:x1][filled] = nxt
            nxt += 1
        return out

    def _grow_patch(self, f: "_Features", labels: np.ndarray, out: np.ndarray, vec: np.ndarray, elev: np.ndarray,
                    box: tuple[int, int, int, int], corner: tuple[int, int], filled: np.ndarray, parent: int,
                    departure: np.ndarray) -> np.ndarray | None:
        """A carved patch grown out to the outline around it: a watershed on the boundary evidence `elev`
        within `box` (y0, y1, x0, x1) from the patch (`filled`, its window's top-left at `corner`) against
        background markers (pixels of other regions, and parent pixels clear of the patch whose colour does
        not depart like the patch's core, whose mean CIELAB departure is `departure` (3,)). None when the
        grown patch is not solid (a leak along a weak outline)."""
        y0, y1, x0, x1 = box
        seed = np.zeros((y1 - y0, x1 - x0), bool)
        seed[corner[0] - y0:corner[0] - y0 + filled.shape[0], corner[1] - x0:corner[1] - x0 + filled.shape[1]] = filled
        mine = (labels[y0:y1, x0:x1] == parent) & (out[y0:y1, x0:x1] == parent) & f.valid[y0:y1, x0:x1]
        strength = float(np.linalg.norm(departure))
        along = vec[y0:y1, x0:x1] @ (departure / strength)
        clear = max(3, int(_GROW_CLEAR * np.sqrt(seed.sum())))
        near = cv2.dilate(seed.astype(np.uint8), np.ones((2 * clear + 1, 2 * clear + 1), np.uint8)).astype(bool)
        markers = np.zeros(seed.shape, np.int16)
        markers[~mine | ((along < _GROW_BACKGROUND * strength) & ~near)] = 2
        markers[seed] = 1
        basin = ndimage.watershed_ift(elev[y0:y1, x0:x1], markers)
        grown = ndimage.binary_fill_holes((basin == 1) & mine) & mine
        if not grown.any():
            return None
        contours, _ = cv2.findContours(grown.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = cv2.contourArea(cv2.convexHull(np.concatenate(contours)))
        if grown.sum() < _GROW_SOLIDITY * max(hull, 1.0):
            return None
        window = elev[y0:y1, x0:x1]

        def rim(mask: np.ndarray) -> float:
            """Mean evidence on the outer ring of a mask (the pixels just outside its edge included)."""
            ring = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~cv2.erode(
                mask.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0
            ).astype(bool)
            return float(window[ring].mean()) if ring.any() else 0.0

        return grown if rim(grown) >= rim(seed) else None

    def _evidence_image(self, pairs: list[dict[str, np.ndarray]], shape: tuple[int, int]) -> np.ndarray:
        """(H, W) uint8: the strongest summed normalised boundary evidence (depth, crease, colour, each over
        its cut threshold) of the pixel pairs each pixel belongs to, 255 = three times a threshold."""
        out = np.zeros(shape, np.float32)
        for axis, e in zip((1, 0), pairs):
            c = _GROW_COLOUR * e["colour"] / self.colour_delta_e
            if "depth" in e:
                c = c + np.where(np.isfinite(e["depth"]), e["depth"], 3 * self.depth_break) / self.depth_break
            if "crease" in e:
                c = c + e["crease"] / self.crease_deg
            if axis == 1:
                out[:, :-1] = np.maximum(out[:, :-1], c)
                out[:, 1:] = np.maximum(out[:, 1:], c)
            else:
                out[:-1] = np.maximum(out[:-1], c)
                out[1:] = np.maximum(out[1:], c)
        return np.clip(out * 85.0, 0, 255).astype(np.uint8)

    def _absorb_shards(self, f: "_Features", labels: np.ndarray, min_area: int) -> np.ndarray:
        """Shards: regions under shard_factor x min_area that touch at least two other such regions (a
        textured frame broken into pieces). Each joins the neighbouring region of at least that size closest
        to it in mean colour; shards with no such neighbour wait until a neighbouring shard has joined one."""
        r = int(labels.max())
        area = np.bincount(labels.reshape(-1), minlength=r + 1)
        small = (area < self.shard_factor * min_area) & (area > 0)
        small[0] = False
        if small.sum() < 3:
            return labels
        nbr = _neighbours(labels)
        shard = np.zeros(r + 1, bool)
        for i, nb in nbr.items():
            if 0 < i <= r and small[i]:
                shard[i] = sum(1 for j in nb if 0 < j <= r and small[j]) >= 2
        if not shard.any():
            return labels
        flat = labels.reshape(-1)
        lab = np.stack([np.bincount(flat, weights=f.lab[..., c].reshape(-1), minlength=r + 1) for c in range(3)], 1)
        lab /= np.maximum(area, 1)[:, None]
        target = np.arange(r + 1)
        todo = set(np.flatnonzero(shard).tolist())
        while todo:
            done = {}
            for i in todo:
                hosts = [int(target[j]) for j in nbr[i] if 0 < j <= r and (not small[j] or (shard[j] and j not in todo))]
                if hosts:
                    done[i] = min(hosts, key=lambda k: float(np.linalg.norm(lab[i] - lab[k])))
            if not done:
                break
            for i, k in done.items():
                target[i] = k
            todo -= set(done)
        return target[labels].astype(np.int32)

    def _absorb_tiny(self, f: "_Features", labels: np.ndarray, pairs: list[dict[str, np.ndarray]], min_area: int) -> np.ndarray:
        """Regions under min_area: dropped when a depth break surrounds them, else absorbed by neighbours."""
        r = int(labels.max())
        area = np.bincount(labels.reshape(-1), minlength=r + 1)
        tiny = (area < min_area) & (area > 0)
        tiny[0] = False
        if not tiny.any():
            return labels
        isolated = np.zeros(r + 1, bool)
        if f.w is not None:
            tot = np.zeros(r + 1)
            brk = np.zeros(r + 1)
            for axis, e in zip((1, 0), pairs):
                n = labels.shape[axis] - 1
                la, lb = _pair(labels, axis, 0, 1, n)
                diff = la != lb
                deep = e["depth"] > self.depth_break
                for side in (la, lb):
                    tot += np.bincount(side[diff], minlength=r + 1)
                    brk += np.bincount(side[diff & deep], minlength=r + 1)
            isolated = brk > 0.6 * np.maximum(tot, 1)
        cleared = tiny[labels]
        dropped = (tiny & isolated)[labels]
        out = np.where(cleared, 0, labels)
        grown = self._grow(f.without(dropped), out, strict=False)
        return np.where(dropped, 0, grown)

    # ----------------------------------------------------------------- scores

    def _scores(self, f: "_Features", labels: np.ndarray, pairs: list[dict[str, np.ndarray]]) -> np.ndarray:
        m = int(labels.max())
        if m == 0:
            return np.zeros(0, np.float32)
        total = np.zeros(m + 1)
        strong = np.zeros(m + 1)
        for axis, e in zip((1, 0), pairs):
            n = labels.shape[axis] - 1
            la, lb = _pair(labels, axis, 0, 1, n)
            diff = la != lb
            s = self._strong(e) | ~e["both"]
            for side in (la, lb):
                total += np.bincount(side[diff], minlength=m + 1)
                strong += np.bincount(side[diff & s], minlength=m + 1)
        evidence = np.where(total > 0, strong / np.maximum(total, 1), 0.5)[1:]
        solidity = _solidity(f, labels, m, self.depth_break)
        return np.clip(0.6 * evidence + 0.4 * solidity, 0.0, 1.0).astype(np.float32)


# ====================================================================== helpers


class _Features:
    """Per-pixel inputs: valid (H, W), inverse depth w (H, W) 1/m or None, normals n (H, W, 3) or None,
    lab (H, W, 3) CIELAB of the median-filtered image, points (H, W, 3) camera-frame metres or None,
    and edge-padded copies for shifted reads."""

    def __init__(self, valid, w, n, lab, pad, depth, points):
        self.valid, self.w, self.n, self.lab, self.pad, self.depth = valid, w, n, lab, pad, depth
        self.points = points
        self.v_pad = np.pad(valid, pad, mode="edge")
        self.w_pad = None if w is None else np.pad(w, pad, mode="edge")
        self.n_pad = None if n is None else np.pad(n, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
        self.lab_pad = np.pad(lab, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
        wide = cv2.GaussianBlur(lab, (0, 0), 2.0)
        self.lab_wide_pad = np.pad(wide, ((pad, pad), (pad, pad), (0, 0)), mode="edge")

    @classmethod
    def build(cls, view: View, span: int) -> "_Features":
        """Features of `view`, padded for reads up to 3 * span + 1 pixels away."""
        valid = view.valid
        lab8 = cv2.cvtColor(cv2.medianBlur(view.rgb, 3), cv2.COLOR_RGB2LAB)
        lab = lab8.astype(np.float32) - np.array([0.0, 128.0, 128.0], np.float32)
        lab[..., 0] *= 100.0 / 255.0
        w = None
        if view.depth_m is not None:
            w = np.where(valid, 1.0 / np.where(valid, view.depth_m, 1.0), 0.0).astype(np.float32)
        n = None
        if view.normals is not None:
            n = np.where(valid[..., None], view.normals, 0.0).astype(np.float32)
        pad = 3 * span + 2
        points = None
        if view.depth_m is not None and n is not None:
            h, wd = valid.shape
            K = view.K if view.K is not None else _nominal_K(wd, h)
            z = np.where(valid, view.depth_m, 0.0).astype(np.float32)
            points = np.empty((h, wd, 3), np.float32)
            points[..., 0] = z * ((np.arange(wd, dtype=np.float32) - K[0, 2]) / K[0, 0])[None, :]
            points[..., 1] = z * ((np.arange(h, dtype=np.float32) - K[1, 2]) / K[1, 1])[:, None]
            points[..., 2] = z
        return cls(valid, w, n, lab, pad, view.depth_m, points)

    def without(self, mask: np.ndarray) -> "_Features":
        """The same features with `mask` pixels made invalid (for growth only; padded copies kept)."""
        g = _Features.__new__(_Features)
        g.__dict__.update(self.__dict__)
        g.valid = self.valid & ~mask
        return g


class _Rag:
    """Region adjacency from labelled pixel pairs: pair (a, b) with a < b, boundary length, share of strong
    pairs, mean colour edge strength, and the shares of the boundary where a (b) is nearer than the other
    by more than the depth break."""

    def __init__(self, a, b, length, strong_frac, mean_colour, a_front, b_front):
        self.a, self.b, self.length = a, b, length
        self.strong_frac, self.mean_colour = strong_frac, mean_colour
        self.a_front, self.b_front = a_front, b_front

    @classmethod
    def build(cls, labels: np.ndarray, pairs: list[dict[str, np.ndarray]], seg: ClassicalSegmenter) -> "_Rag":
        r1 = int(labels.max()) + 1
        keys, strong, colour, step = [], [], [], []
        for axis, e in zip((1, 0), pairs):
            n = labels.shape[axis] - 1
            la, lb = _pair(labels, axis, 0, 1, n)
            sel = (la != lb) & (la > 0) & (lb > 0)
            a, b = la[sel].astype(np.int64), lb[sel].astype(np.int64)
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            keys.append(lo * r1 + hi)
            strong.append(seg._strong(e)[sel])
            colour.append(e["colour"][sel])
            if "step" in e:
                st = np.where(e["depth"][sel] > seg.depth_break, np.sign(e["step"][sel]), 0.0)
            else:
                st = np.zeros(a.size, np.float32)
            step.append(np.where(a == lo, st, -st))
        k = np.concatenate(keys)
        uniq, inv = np.unique(k, return_inverse=True)
        cnt = np.bincount(inv).astype(np.float64)
        st = np.concatenate(step)
        return cls(
            (uniq // r1).astype(np.int64),
            (uniq % r1).astype(np.int64),
            cnt,
            np.bincount(inv, weights=np.concatenate(strong).astype(np.float64)) / cnt,
            np.bincount(inv, weights=np.concatenate(colour).astype(np.float64)) / cnt,
            np.bincount(inv, weights=(st > 0).astype(np.float64)) / cnt,
            np.bincount(inv, weights=(st < 0).astype(np.float64)) / cnt,
        )

    def front_of(self) -> dict[int, list[int]]:
        """Occluder → regions it stands in front of: a quarter of their shared boundary or more steps
        nearer to the occluder by over the depth break, and almost none steps the other way."""
        out: dict[int, list[int]] = {}
        for a, b, fa, fb, n in zip(self.a, self.b, self.a_front, self.b_front, self.length):
            if n < 3:
                continue
            if fa >= 0.25 and fb < 0.05:
                out.setdefault(int(a), []).append(int(b))
            elif fb >= 0.25 and fa < 0.05:
                out.setdefault(int(b), []).append(int(a))
        return out


class _RegionStats:
    """Per-region mean colour (R+1, 3) and least-squares planes of the back-projected points."""

    def __init__(self, lab, centroid, normal, planar, depth):
        self.lab, self.centroid, self.normal, self.planar, self.depth = lab, centroid, normal, planar, depth

    @classmethod
    def build(cls, f: _Features, labels: np.ndarray, r: int, rel: float, step: int = 2) -> "_RegionStats":
        """Statistics over every `step`-th pixel in each direction; `rel` bounds a plane's thickness
        (standard deviation off the plane) as a share of its depth."""
        sub = labels[::step, ::step]
        flat = sub.reshape(-1)
        lab_s = f.lab[::step, ::step].reshape(-1, 3)
        cnt = np.maximum(np.bincount(flat, minlength=r + 1), 1).astype(np.float64)
        lab = np.stack([np.bincount(flat, weights=lab_s[:, c], minlength=r + 1) for c in range(3)], 1)
        lab /= cnt[:, None]
        if f.w is None or f.depth is None:
            return cls(lab, None, None, None, None)
        h, w = labels.shape
        sel = (flat > 0) & f.valid[::step, ::step].reshape(-1)
        if f.points is not None:
            pts = f.points[::step, ::step].reshape(-1, 3)[sel].astype(np.float64)
        else:  # pixel-scaled camera coordinates: a linear map of metric ones, so planes stay planes
            z = f.depth[::step, ::step].reshape(-1)[sel].astype(np.float64)
            v, u = np.divmod(np.flatnonzero(sel), sub.shape[1])
            pts = np.stack([u * step * z / max(h, w), v * step * z / max(h, w), z], 1)
        lbl = flat[sel]
        n = np.maximum(np.bincount(lbl, minlength=r + 1), 1).astype(np.float64)
        mean = np.stack([np.bincount(lbl, weights=pts[:, i], minlength=r + 1) for i in range(3)], 1) / n[:, None]
        d = pts - mean[lbl]
        cov = np.empty((r + 1, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                cov[:, i, j] = cov[:, j, i] = np.bincount(lbl, weights=d[:, i] * d[:, j], minlength=r + 1) / n
        evals, evecs = np.linalg.eigh(cov)
        normal = evecs[:, :, 0]
        thickness = np.sqrt(np.maximum(evals[:, 0], 0.0))
        planar = (thickness <= 0.5 * rel * np.maximum(mean[:, 2], _EPS)) & (n >= 8)
        return cls(lab, mean, normal, planar, mean[:, 2])

    def coplanar(self, a: int, b: int, rel: float) -> bool:
        """Both centroids lie on the other's plane within `rel` of their depth, normals within ~8 degrees."""
        na, nb = self.normal[a], self.normal[b]
        if abs(float(na @ nb)) < np.cos(np.radians(8.0)):
            return False
        gap = self.centroid[b] - self.centroid[a]
        tol = rel * max(self.depth[a], self.depth[b])
        return abs(float(gap @ na)) < tol and abs(float(gap @ nb)) < tol


def _colour_residual(f: _Features, labels: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """Per selected region (sel (R+1,) bool), a robust quadratic colour field over image position, fitted on
    a grid of about 160 x 120 pixels (three passes, the later ones without outliers); returns each pixel's
    CIELAB departure (H, W, 3) float32 from its region's field, evaluated every step // 2 pixels (0 outside
    selected regions)."""
    h, w = labels.shape
    r1 = sel.size
    step = max(1, int(round(max(h, w) / 160)))
    lbl = labels[::step, ::step].reshape(-1)
    yy, xx = np.mgrid[0:h:step, 0:w:step]
    u, v = xx.reshape(-1) / w - 0.5, yy.reshape(-1) / h - 0.5
    use = sel[lbl] & f.valid[::step, ::step].reshape(-1)
    lab = f.lab[::step, ::step].reshape(-1, 3).astype(np.float64)
    basis = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], 1)
    prods = [(i, j, basis[:, i] * basis[:, j]) for i in range(6) for j in range(i, 6)]
    rhs = [(i, c, basis[:, i] * lab[:, c]) for i in range(6) for c in range(3)]
    weight = use.astype(np.float64)
    coef = np.zeros((r1, 6, 3))
    for _ in range(3):
        ata = np.empty((r1, 6, 6))
        for i, j, p in prods:
            ata[:, i, j] = ata[:, j, i] = np.bincount(lbl, weights=weight * p, minlength=r1)
        atb = np.empty((r1, 6, 3))
        for i, c, p in rhs:
            atb[:, i, c] = np.bincount(lbl, weights=weight * p, minlength=r1)
        coef = np.linalg.solve(ata + np.eye(6)[None] * 1e-6, atb)
        res = np.sqrt(((lab - np.einsum("nk,nkc->nc", basis, coef[lbl])) ** 2).sum(1))
        typical = np.bincount(lbl, weights=res * use, minlength=r1) / np.maximum(np.bincount(lbl, weights=use.astype(np.float64), minlength=r1), 1)
        weight = (use & (res < np.maximum(2.0 * typical[lbl], 2.0))).astype(np.float64)
    coef32 = np.where(sel[:, None, None], coef, 0.0).astype(np.float32)
    fine = max(1, step // 2)
    lab_g = labels[::fine, ::fine]
    gh, gw = lab_g.shape
    uf = (np.arange(0, w, fine, dtype=np.float32) / w - 0.5)[None, :]
    vf = (np.arange(0, h, fine, dtype=np.float32) / h - 0.5)[:, None]
    pred = np.broadcast_to(coef32[:, 0, :][lab_g], (gh, gw, 3)).copy()
    for k, t in enumerate((uf, vf, uf * uf, uf * vf, vf * vf), start=1):
        pred += np.broadcast_to(t, (gh, gw))[..., None] * coef32[:, k, :][lab_g]
    if fine > 1:
        pred = np.repeat(np.repeat(pred, fine, axis=0), fine, axis=1)[:h, :w]
    inside = sel[labels] & f.valid
    return np.where(inside[..., None], f.lab - pred, 0.0).astype(np.float32)


def _neighbours(labels: np.ndarray) -> dict[int, dict[int, int]]:
    """Region adjacency of a label map (H, W): label → {neighbour label: shared 4-neighbour pairs}; the
    image border is label max + 1 and invalid pixels are label 0."""
    r = int(labels.max())
    r1 = r + 2
    padded = np.pad(labels, 1, constant_values=r + 1)
    keys = []
    for a, b in ((padded[:, 1:], padded[:, :-1]), (padded[1:], padded[:-1])):
        sel = a != b
        lo, hi = np.minimum(a[sel], b[sel]).astype(np.int64), np.maximum(a[sel], b[sel]).astype(np.int64)
        keys.append(lo * r1 + hi)
    uniq, cnt = np.unique(np.concatenate(keys), return_counts=True)
    nbr: dict[int, dict[int, int]] = {}
    for k, c in zip(uniq, cnt):
        a, b = int(k // r1), int(k % r1)
        nbr.setdefault(a, {})[b] = int(c)
        nbr.setdefault(b, {})[a] = int(c)
    return nbr


def _island_fragments(nbr: dict[int, dict[int, int]], area: np.ndarray, p: int, min_area: int) -> list[int]:
    """Regions under a quarter of region p's area reachable from p through such regions, less those (and,
    in turn, theirs) touching anything but p, the image border, tiny regions or one another."""
    r = area.size - 1

    def small(i: int) -> bool:
        return 0 < i <= r and i != p and area[i] < 0.25 * area[p]

    group = {i for i in nbr[p] if small(i)}
    todo = list(group)
    while todo:
        for j in nbr[todo.pop()]:
            if small(j) and j not in group:
                group.add(j)
                todo.append(j)

    def allowed(j: int) -> bool:
        return j in (p, r + 1) or j in group or (0 < j <= r and area[j] < min_area)

    changed = True
    while changed:
        changed = False
        for i in list(group):
            if not all(allowed(j) for j in nbr[i]):
                group.discard(i)
                changed = True
    return sorted(group)


def _near_groups(labels: np.ndarray, members: list[int], area: np.ndarray) -> list[list[int]]:
    """Members (region labels) linked when one, grown by _ISLAND_GAP of its size, reaches the other;
    the linked groups of two or more. Each member is grown once, within its own bounding box."""
    h, w = labels.shape
    boxes = ndimage.find_objects(labels, max_label=max(members))
    member = set(members)
    root = {i: i for i in members}

    def find(i: int) -> int:
        while root[i] != i:
            i = root[i]
        return i

    for a in members:
        g = max(2, int(round(_ISLAND_GAP * np.sqrt(area[a]))))
        ys, xs = boxes[a - 1]
        y0, y1, x0, x1 = max(0, ys.start - g), min(h, ys.stop + g), max(0, xs.start - g), min(w, xs.stop + g)
        crop = labels[y0:y1, x0:x1]
        grown = cv2.dilate((crop == a).astype(np.uint8), np.ones((2 * g + 1, 2 * g + 1), np.uint8)).astype(bool)
        for b in np.unique(crop[grown]):
            if int(b) in member and int(b) != a:
                root[find(a)] = find(int(b))
    groups: dict[int, list[int]] = {}
    for i in members:
        groups.setdefault(find(i), []).append(i)
    return [sorted(g) for g in groups.values() if len(g) >= 2]


def _mark(shape: tuple[int, int], cuts: list[np.ndarray]) -> np.ndarray:
    """(H, W) bool: pixels on either side of a cut horizontal (cuts[0]) or vertical (cuts[1]) pair."""
    out = np.zeros(shape, bool)
    out[:, :-1] |= cuts[0]
    out[:, 1:] |= cuts[0]
    out[:-1, :] |= cuts[1]
    out[1:, :] |= cuts[1]
    return out


def _outside(step: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How far `step` lies outside the interval between a and b (elementwise, >= 0): zero when the change
    across a pair is what the slopes on its two sides predict (plane, crease, curvature, gradient)."""
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    return np.maximum(lo - step, 0.0) + np.maximum(step - hi, 0.0)


def _nominal_K(width: int, height: int) -> np.ndarray:
    """A 70-degree pinhole, used only for the sign of crease convexity when a view comes without a camera."""
    f = 0.5 * width / np.tan(np.radians(35.0))
    return np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]])


def _pair(x: np.ndarray, axis: int, off_p: int, off_q: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Values at p + off_p and p + off_q for each pair (p, p+1) along `axis`, offsets clamped to the image."""
    size = x.shape[axis]
    idx = np.arange(n)
    ip = np.clip(idx + off_p, 0, size - 1)
    iq = np.clip(idx + off_q, 0, size - 1)
    return np.take(x, ip, axis=axis), np.take(x, iq, axis=axis)


def _shift(xp: np.ndarray, axis: int, off: int, n: int, pad: int) -> np.ndarray:
    """Values of the padded array at p + off for pairs p = 0..n-1 along `axis`, other axis unpadded."""
    other = 1 - axis
    sl = [slice(None)] * xp.ndim
    sl[axis] = slice(pad + off, pad + off + n)
    sl[other] = slice(pad, xp.shape[other] - pad)
    return xp[tuple(sl)]


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between unit vectors a, b (..., 3)."""
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def _relabel_by_area(labels: np.ndarray, max_masks: int) -> np.ndarray:
    """Relabel 1..M by decreasing area, keeping at most max_masks (the rest become 0)."""
    r = int(labels.max())
    area = np.bincount(labels.reshape(-1), minlength=r + 1)
    area[0] = 0
    order = np.argsort(-area, kind="stable")
    order = order[area[order] > 0][:max_masks]
    remap = np.zeros(r + 1, np.int32)
    remap[order] = np.arange(1, order.size + 1, dtype=np.int32)
    return remap[labels]


def _solidity(f: _Features, labels: np.ndarray, m: int, depth_break: float) -> np.ndarray:
    """(M,) area over convex-hull area per mask; hull pixels nearer than the mask's inverse-depth plane
    (least squares w = αu + βv + γ over the mask) count as covered by an occluder."""
    h, w = labels.shape
    coef = None
    if f.w is not None:
        step = 2
        sub = labels[::step, ::step].reshape(-1)
        v, u = np.divmod(np.arange(sub.size), labels[::step, ::step].shape[1])
        u = u.astype(np.float64) * step / w
        v = v.astype(np.float64) * step / h
        wf = f.w[::step, ::step].reshape(-1).astype(np.float64)
        sel = (sub > 0) & f.valid[::step, ::step].reshape(-1)
        lbl, uu, vv, ww = sub[sel], u[sel], v[sel], wf[sel]
        terms = [uu * uu, uu * vv, uu, vv * vv, vv, np.ones_like(uu), uu * ww, vv * ww, ww]
        s = np.stack([np.bincount(lbl, weights=t, minlength=m + 1) for t in terms], 1)
        A = np.empty((m + 1, 3, 3))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = s[:, 0], s[:, 1], s[:, 2]
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = s[:, 1], s[:, 3], s[:, 4]
        A[:, 2, 0], A[:, 2, 1], A[:, 2, 2] = s[:, 2], s[:, 4], s[:, 5]
        rhs = s[:, 6:9]
        A += np.eye(3)[None] * 1e-9
        coef = np.linalg.solve(A, rhs[..., None])[..., 0]
    out = np.zeros(m, np.float32)
    boxes = _boxes(labels, m)
    for i in range(1, m + 1):
        y0, y1, x0, x1 = boxes[i]
        crop = labels[y0:y1, x0:x1] == i
        area = int(crop.sum())
        contours, _ = cv2.findContours(crop.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = cv2.convexHull(np.concatenate(contours))
        hull_mask = np.zeros(crop.shape, np.uint8)
        cv2.fillConvexPoly(hull_mask, hull, 1)
        hull_mask = hull_mask.astype(bool) | crop
        missing = hull_mask & ~crop
        covered = 0
        if coef is not None and missing.any():
            yy, xx = np.nonzero(missing)
            wpix = f.w[y0:y1, x0:x1][yy, xx]
            okp = f.valid[y0:y1, x0:x1][yy, xx]
            plane = coef[i, 0] * (xx + x0) / w + coef[i, 1] * (yy + y0) / h + coef[i, 2]
            covered = int((okp & (wpix > plane * (1.0 + depth_break))).sum())
        out[i - 1] = min(1.0, (area + covered) / max(int(hull_mask.sum()), 1))
    return out


def _boxes(labels: np.ndarray, m: int) -> np.ndarray:
    """(M+1, 4) bounding boxes y0, y1, x0, x1 (exclusive ends) of labels 1..M."""
    out = np.zeros((m + 1, 4), int)
    for i, sl in enumerate(ndimage.find_objects(labels, max_label=m), start=1):
        if sl is not None:
            out[i] = (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)
    return out
