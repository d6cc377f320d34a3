"""The geometric steps of a reasoning round: pruning, re-cutting pipes, plates and fixtures, handing points off the
surfaces to their objects, joining fragments, assembling openings, and cutting runs at joints, branches and walls;
point groups they find are tried as objects through `Relabelling`."""

from __future__ import annotations

import numpy as np

from .lifting import (Evidence, join_sanitary_pieces, merge_compact_fragments, merge_coplanar_fragments,
                      split_pipes_at_junctions)
from .settings import DEVICES

SHEET_RMS_M = 0.004
"""Widest RMS off their common plane (metres) of an unknown's parts taken as the scan lines of one thin sheet: a
plate's lines fit within 2 mm, parallel pipes side by side 5 mm or more (their round faces)."""


PROUD_PIECE_M = 0.05
"""Farthest off a run's fitted circle (metres) the points of a pipe piece lie that joins the run before the
results (pieces mid-job join within 3 cm)."""
PROUD_PIECE_MIN = 5
"""Fewest points of such a piece."""
SCREEN_TOP_M = 1.6
"""Highest top above the floor (metres) of two partition pieces taken as one free screen whatever seam seems to
part them (a urinal screen's top stands at 1.3-1.35 m, a cubicle's plates at 1.95-2.15 m)."""
SCREEN_TALL_M = 1.2
"""Tallest such a screen (metres; urinal screens stand 0.8-0.9 m tall)."""
URINAL_MIN_POINTS = 40
"""Fewest points of an unnamed instance taken as a urinal when labelled again on its own points (a bowl the masks
named nothing for the wall they took with it; the pieces of a urinal named so were smaller)."""


class GeometricSteps:
    """The geometric steps of a `SegmentJob` (it provides doc, loop, imap, scene, sim, inputs, trace, _relabel,
    _candidates, _relabel_record, _site_walls, _site_planes and _gaussians)."""

    def _settle_instances(self) -> None:
        """The round's geometric work before the scene graph: instances too small pruned; then re-cut into runs,
        plates and fixtures, joined across views, assembled and cut at joints, branches and walls (the re-cuts, the
        assembly and the branch and wall cuts with recut_by_geometry)."""
        assert self.imap is not None
        L = self.loop
        dropped = self.imap.prune(L.min_instance_points, min_small=L.min_device_points, small_ok=self._small_device)
        if dropped:
            self.trace("prune", f"dropped {len(dropped)} instances left with fewer than {L.min_instance_points} points",
                       instances=dropped)
        if L.recut_by_geometry:
            self._recut_pieces()
        self._join_fragments()
        if L.recut_by_geometry:
            self._assemble_pieces()
        tees = self.doc.setdefault("tees", [])
        cut = split_pipes_at_junctions(self.imap, self.scene.xyz, known_joints=tees)
        if cut:
            self.trace("split_pipes", f"cut {len(cut)} pipe segments off runs at tees and devices (one segment per "
                       "joint-to-joint run)", pairs=[list(p) for p in cut])
        if L.recut_by_geometry:
            self._cut_branches_and_walls()

    def _recut_pieces(self) -> None:
        """Pipes re-cut into straight runs, partitions into single plates, basin rows into fixtures; points off the
        surfaces, free clusters, panes set in the walls' openings, drop ends and pipe bulges tried as objects of their
        own; runs grown along their axes."""
        from .plates import resegment_plates

        assert self.imap is not None
        self._recut_runs()
        self._pipes_off_surfaces()
        self._split_fixture_rows()
        self._hidden = self._hidden_plates()
        cut = resegment_plates(self.imap, self.scene.xyz, hidden=self._hidden)
        if cut:
            self.trace("plates", f"re-cut partition instances into {len(cut)} single plates ({len(self._hidden)} "
                       "plates the splat holds and the scan did not see among the cutters)", plates=cut)
        self._surface_handover()
        self._surface_grilles()
        self._crop_weak_fixtures()
        self._unknown_plates()
        self._unknown_parts()
        self._hidden_runs()
        self._free_pieces()
        self._recessed_panes()
        self._drop_ends()
        self._inline_devices()
        self._grow_runs()

    def _join_fragments(self) -> None:
        """Fragments of one object seen apart joined: coplanar touching pieces of one label, 'pipes' lying in a
        partition's plane (`plates.bars_in_plates`), touching pieces of one compact fixture, a urinal's rim named a
        basin."""
        from .plates import bars_in_plates

        assert self.imap is not None
        tees = self.doc.setdefault("tees", [])
        joined = merge_coplanar_fragments(self.imap, self.scene.xyz, apart=self._seam_apart, known_joints=tees)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} coplanar touching fragments of the same label",
                       pairs=[list(p) for p in joined])
        joined = bars_in_plates(self.imap, self.scene.xyz)
        if joined:
            self.trace("merge_fragments", f"gave {len(joined)} 'pipes' lying in a partition's plane and touching it to "
                       "that plate (a strip of a screen seen at a grazing angle)", pairs=[list(p) for p in joined])
        self._pipe_sheets()
        joined = merge_compact_fragments(self.imap, self.scene.xyz)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} touching fragments of one compact fixture",
                       pairs=[list(p) for p in joined])
        joined = join_sanitary_pieces(self.imap, self.scene.xyz)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} small pieces named basin or urinal to the fixture of "
                       "the other kind that they touch and fit (a urinal's rim seen alone and named a basin)",
                       pairs=[list(p) for p in joined])

    def _proud_pipe_pieces(self) -> None:
        """Before the results, the pipe pieces of PROUD_PIECE_MIN points or more still apart from their run that lie
        within PROUD_PIECE_M of its fitted circle (a collar, or the run's far side, seen 2-4 cm proud of the circle
        fitted to its seen side) join it (`pipes.absorb_pipe_pieces`); only then, when no device search comes
        after: mid-job such a piece may be a valve's body, and a stub of one or two points entering the wall
        beside a run is never one."""
        from .pipes import absorb_pipe_pieces

        assert self.imap is not None
        joined = absorb_pipe_pieces(self.imap, self.scene.xyz, walls=self._site_walls(), tol_m=PROUD_PIECE_M,
                                    min_points=PROUD_PIECE_MIN)
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} pipe pieces standing within {PROUD_PIECE_M} m of "
                       "their run's circle to the run", pairs=[list(p) for p in joined])

    def _pipe_sheets(self) -> None:
        """Pipes lying three or more together in one thin upright sheet (`surfaces.plate_groups`, SHEET_RMS_M) are
        the scan lines of a plate seen at a grazing angle (a cubicle side seen along its face), not pipes: each
        sheet is tried as one object (`_candidates`, neither pipe nor surface) and, when the VLM does not name it
        with confidence, stays one instance whose observations count as unnamed."""
        from .lifting import Evidence, Instance
        from .surfaces import SURFACES, plate_groups

        assert self.imap is not None
        ids = sorted(i for i, inst in self.imap.instances.items() if inst.label == "pipe")
        sheets = plate_groups(self.scene.xyz, [self.imap.points_of(i) for i in ids], rms_m=SHEET_RMS_M,
                              group_spread_m=0.1, min_members=3)
        if not sheets:
            return
        tried, kept = self._candidates(sheets, "scan lines of one thin upright sheet, named pipes one by one",
                                       set(SURFACES) | {"pipe"})
        unnamed = []
        for sheet in sheets:
            owners = sorted({int(o) for o in self.imap.owner[sheet] if o >= 0 and o not in kept})
            if not owners:
                continue
            new = self.imap.next_id
            self.imap.next_id += 1
            seen = [e for o in owners for e in self.imap.instances[o].evidence]
            self.imap.instances[new] = Instance(new, [Evidence(**{**e.to_dict(), "label": "unknown"}) for e in seen])
            for o in owners:
                self.imap.owner[self.imap.points_of(o)] = new
                del self.imap.instances[o]
            unnamed.append(new)
        self.trace("merge_fragments", f"{len(sheets)} groups of three or more 'pipes' lay in one thin upright sheet "
                   f"(a plate's scan lines); the VLM named {len(kept)} as one object, {len(unnamed)} stay unnamed",
                   candidates=tried, kept=kept, unnamed=unnamed)

    def _assemble_pieces(self) -> None:
        """Pieces lying in a window's, door's or light's outline joined to it, openings trimmed to the wall and filled
        from it, grilles trimmed to their slotted faces, small pipe pieces joined to their runs, fittings named
        devices given back to their pipes."""
        from .assembly import assemble, fill_opening, join_trims, trim_to_opening
        from .pipes import absorb_pipe_pieces, fittings_not_devices
        from .surfaces import trim_to_grilles

        assert self.imap is not None
        L = self.loop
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
        trimmed = trim_to_grilles(self.imap, self.scene.xyz, self.scene.rgb, self._site_planes())
        if trimmed:
            self.trace("assemble", f"gave the wall or ceiling around {len(trimmed)} vents' slotted faces back to the "
                       "surface", vents={str(k): v for k, v in trimmed.items()})
        filled = fill_opening(self.imap, self.scene.xyz, self._walls_facing_room())
        if filled:
            self.trace("assemble", f"{len(filled)} windows took {sum(filled.values())} points recessed in their "
                       "openings that a wall held", windows={str(k): v for k, v in filled.items()})
        joined = absorb_pipe_pieces(self.imap, self.scene.xyz, walls=self._site_walls())
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} small pipe pieces to the run whose axis holds "
                       "them", pairs=[list(p) for p in joined])
        back = fittings_not_devices(self.imap, self.scene.xyz, tees=self.doc.setdefault("tees", []))
        if back:
            self.trace("merge_fragments", f"gave {len(back)} 'valves' and 'sprinklers' hugging a pipe (a collar, "
                       "a clamp, an elbow, a stretch of the run; no valve body bulging out, no head below a drop) "
                       "back to that pipe", pairs=[list(p) for p in back])

    def _cut_branches_and_walls(self) -> None:
        """Runs cut where a thin branch leaves them and where they pass through a wall; stripes on a surface given
        back to it; unknowns labelled again and their cores tried; windows standing on the floor tried whole;
        fixtures grown; dim lights, flat doors and flat partitions given back; collinear pieces bridged; stubs
        beyond end valves, plumb columns and elbows into walls cut off as pipes."""
        from .pipes import branch_stubs, bridge_runs, cut_at_branches, stripes_to_surfaces
        from .recut import grow_fixtures
        from .stubs import stubs_beyond_devices
        from .surfaces import dim_lights, fixtures_off_surfaces, flat_in_walls
        from .walls import cut_at_walls

        assert self.imap is not None
        tees = self.doc.setdefault("tees", [])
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
            self.trace("surfaces", f"gave {len(back)} 'pipes' and 'valves' lying on a wall, floor or ceiling plane "
                       "back to that surface (a bar among them standing off it stays a pipe)",
                       pairs=[list(p) for p in back])
        self._relabel_unknowns()
        self._unknown_cores()
        self._standing_windows()
        grown = grow_fixtures(self.imap, self.scene.xyz, planes)
        if grown:
            self.trace("merge_fragments", f"grew {len(grown)} fixtures over the free scan points and small "
                       "pieces beside them", grown=grown)
        back = dim_lights(self.imap, self.scene.xyz, self.scene.rgb, ceiling_z=self.doc["site"]["ceiling_z"])
        if back:
            self.trace("surfaces", f"gave {len(back)} 'lights' lying in the ceiling's plane, no brighter than the "
                       "ceiling around them, back to the ceiling", pairs=[[k, v] for k, v in back.items()])
        back = flat_in_walls(self.imap, self.scene.xyz, self._site_walls())
        if back:
            self.trace("surfaces", f"gave {len(back)} 'doors' and 'partitions' lying flat in their wall's face (no "
                       "leaf set back or standing proud, no frame standing out) back to the wall",
                       pairs=[[k, v] for k, v in back.items()])
        back = fixtures_off_surfaces(self.imap, self.scene.xyz, planes)
        if back:
            self.trace("surfaces", f"gave {sum(back.values())} points of {len(back)} urinals and basins lying on a "
                       "wall or floor plane back to that surface (a wall-hung fixture stands off it)",
                       fixtures={str(k): v for k, v in back.items()})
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
        self._wall_entries()
        self._join_weak_pieces()

    def _join_weak_pieces(self) -> None:
        """Pieces nobody named, or named too weakly to report, are tried together with the named fixture they touch
        (`recut.touching_pieces`, largest unions first, each instance in one union a round): the union is kept when
        the VLM names it that fixture as surely as the fixture alone (less 0.05: a urinal's bowl and its unnamed
        lip), else both keep their points. Two weak pieces are not joined: a union of them named anything was a
        patch of wall more often than a fixture."""
        from .recut import touching_pieces
        from .results import too_weak_to_report

        assert self.imap is not None
        imap, L = self.imap, self.loop
        weak = {i for i, inst in imap.instances.items() if inst.label == "unknown" or too_weak_to_report(inst, L)}
        used: set[int] = set()
        joined = []
        for a, b in touching_pieces(imap, self.scene.xyz, weak, min_points=L.min_instance_points):
            if used & {a, b} or a not in imap.instances or b not in imap.instances:
                continue
            group = np.concatenate([imap.points_of(a), imap.points_of(b)])
            made = self._union_as(b, group, "a piece nobody named with the fixture it touches")
            if made is not None:
                used |= {a, b}
                joined.append({"pieces": [a, b], "instance": made, "label": imap.instances[made].label})
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} pieces nobody named (or named too weakly) to the "
                       "fixture they touch: the VLM named each union that fixture", joined=joined)

    def _union_as(self, host: int, group: np.ndarray, why: str) -> int | None:
        """Try the points `group` (index array holding host's points and more) as one object: kept when the VLM
        names it host's label as surely as host alone (less 0.05, from report_min_probability); the new
        instance's id, else None (every point back with its owner)."""
        assert self.imap is not None
        inst, L = self.imap.instances[host], self.loop
        refused = set(self.inputs.vocabulary) - {inst.label}
        floor = max(L.report_min_probability, inst.probability - 0.05)
        _, kept = self._candidates([group], why, refused, min_prob=floor)
        return kept[0] if kept else None

    def _surface_handover(self) -> None:
        """Scan points standing off the walls, floor and ceiling go to the object beside them; clusters of them left
        over are tried as objects of their own (`_candidates`, kept from off_surface_prob_min: off the plane,
        the surface is no likelier than a doubtful object), else they go back to the surface; so are the level
        sheets under the ceiling those clusters broke up (`surfaces.ceiling_sheets`: a sparsely scanned
        luminaire)."""
        from .surfaces import SURFACES, ceiling_sheets, off_surface_candidates, reclaim_off_surface

        assert self.imap is not None
        planes = self._site_planes()
        gained = reclaim_off_surface(self.imap, self.scene.xyz, planes)
        if gained:
            self.trace("surfaces", f"handed {sum(gained.values())} points standing off the walls, floor and ceiling to "
                       f"the {len(gained)} objects beside them", gained={str(k): v for k, v in gained.items()})
        p_min = self.loop.off_surface_prob_min
        for find, why, what in (
                (off_surface_candidates, "points standing off a wall, floor or ceiling",
                 "clusters stood off the walls, floor and ceiling"),
                (ceiling_sheets, "a level sheet hanging under the ceiling",
                 "level sheets hung under the ceiling, scanned sparsely")):
            groups = find(self.imap, self.scene.xyz, planes)
            tried, kept = self._candidates(groups, why, set(SURFACES), min_prob=p_min)
            if tried:
                self.trace("surfaces", f"{len(tried)} {what}; kept {len(kept)} the VLM named an object with "
                           f"probability {p_min} or more, the rest went back to the surface", candidates=tried,
                           kept=kept)

    def _surface_grilles(self) -> None:
        """Dark-slotted patches of a wall or ceiling (`surfaces.slotted_patches`: a grille flush with the surface
        that its mask swallowed) are tried as vents (`_candidates`, kept from off_surface_prob_min), each patch
        once; the others go back to the surface."""
        from .surfaces import slotted_patches

        assert self.imap is not None
        asked = self.doc.setdefault("grilles_asked", [])
        groups = []
        for g in slotted_patches(self.imap, self.scene.xyz, self.scene.rgb):
            centre = self.scene.xyz[g].mean(axis=0)
            if any(np.linalg.norm(centre - np.asarray(c)) < 0.05 for c in asked):
                continue
            asked.append(centre.tolist())
            groups.append(g)
        refused = set(self.inputs.vocabulary) - {"vent"}
        tried, kept = self._candidates(groups, "dark slots in a wall or ceiling", refused,
                                       min_prob=self.loop.off_surface_prob_min)
        if tried:
            self.trace("surfaces", f"{len(tried)} patches of the walls and ceiling hold dark slots; the VLM named "
                       f"{len(kept)} a grille", candidates=tried, kept=kept)

    def _doubtful_to_ask(self, memo: str, *, unknown: bool = False, doubtful: tuple[str, ...] = ()):
        """(id, instance, point indices) of the instances named too weakly to report (not a surface, pipe or
        unknown), or named one of `doubtful` under label_prob_min, or with `unknown` of the unknown instances,
        whose points changed since a step last asked about them, recorded per step in doc[memo]."""
        from .results import too_weak_to_report
        from .surfaces import SURFACES

        assert self.imap is not None
        asked = self.doc.setdefault(memo, {})
        for inst_id, inst in list(self.imap.instances.items()):
            if unknown:
                if inst.label != "unknown":
                    continue
            elif inst.label in (*SURFACES, "pipe", "unknown") or not (
                    too_weak_to_report(inst, self.loop)
                    or (inst.label in doubtful and inst.probability < self.loop.label_prob_min)):
                continue
            idx = self.imap.points_of(inst_id)
            if asked.get(str(inst_id)) != len(idx):
                asked[str(inst_id)] = len(idx)
                yield inst_id, inst, idx

    def _crop_weak_fixtures(self) -> None:
        """Fixtures named too weakly to report whose mask leaked over the wall or ceiling they are mounted on are
        cropped to the box of their points off the surface (`surfaces.off_plane_crop`) and the crop asked again
        (`_candidates`, kept only as the same label from label_prob_min); the rest stays with the instance. An
        instance is asked about again only when its points changed (doc["crops_asked"])."""
        from .surfaces import off_plane_crop

        planes = self._site_planes()
        for inst_id, inst, idx in self._doubtful_to_ask("crops_asked"):
            inside = off_plane_crop(self.scene.xyz[idx], planes)
            if inside is None:
                continue
            refused = set(self.inputs.vocabulary) - {inst.label}
            tried, kept = self._candidates([idx[inside]], f"a weakly named {inst.label} cropped to its part off "
                                           "the surface it is mounted on", refused)
            self.trace("surfaces", f"cropped a weakly named {inst.label} to its part off the surface; the VLM "
                       f"{'named it so with confidence' if kept else 'did not confirm it'}", instance=inst_id,
                       candidates=tried, kept=kept)

    def _unknown_plates(self) -> None:
        """The upright plates standing off the site's surfaces in an unknown instance that is more than one plate
        (`plates.standing_plates`: a mask over a cubicle row's corner, two fronts and the side behind them, named
        nothing for its L shape) tried as objects of their own (`_candidates`, neither surface nor pipe); the rest
        stays unknown. An instance is asked about again only when its points changed (doc["unknown_plates"])."""
        from .plates import standing_plates
        from .surfaces import SURFACES

        planes = self._site_planes()
        groups = []
        for _, _, idx in self._doubtful_to_ask("unknown_plates", unknown=True):
            groups.extend(idx[q] for q in standing_plates(self.scene.xyz[idx], planes))
        tried, kept = self._candidates(groups, "an upright plate of an unknown instance holding several",
                                       set(SURFACES) | {"pipe"})
        if tried:
            self.trace("plates", f"{len(tried)} upright plates stood off the surfaces in unknown instances holding "
                       f"more than one; the VLM named {len(kept)} of them with confidence", candidates=tried,
                       kept=kept)

    def _unknown_parts(self) -> None:
        """The parts of an unknown instance standing off the site's surfaces (`surfaces.off_surface_parts`: a pipe
        or a fixture a mask took with the wall or ceiling around it) tried as objects of their own (`_candidates`,
        not as a surface); the rest stays unknown. Parts that lie three or more together in one thin upright sheet
        (`surfaces.plate_groups`, SHEET_RMS_M) are the scan lines of a plate seen at a grazing angle, not pipes:
        they are tried together as one object, neither surface nor pipe, and never one by one. An instance is asked
        about again only when its points changed (doc["unknown_parts"])."""
        from .surfaces import SURFACES, off_surface_parts, plate_groups

        planes = self._site_planes()
        parts = []
        for _, _, idx in self._doubtful_to_ask("unknown_parts", unknown=True):
            parts.extend(idx[part] for part in off_surface_parts(self.scene.xyz[idx], planes))
        sheets = plate_groups(self.scene.xyz, parts, rms_m=SHEET_RMS_M, group_spread_m=0.1, min_members=3)
        in_sheet = np.zeros(len(self.scene.xyz), bool)
        for sheet in sheets:
            in_sheet[sheet] = True
        tried, kept = self._candidates(sheets, "scan lines of one upright sheet inside an unknown instance",
                                       set(SURFACES) | {"pipe"})
        more = self._candidates([p for p in parts if not in_sheet[p].any()],
                                "a part of an unknown instance standing off the surfaces", set(SURFACES))
        tried, kept = tried + more[0], kept + more[1]
        if tried:
            self.trace("surfaces", f"{len(tried)} parts of unknown instances stood off the walls, floor and ceiling "
                       f"({len(sheets)} sheets of scan lines among them); the VLM named {len(kept)} of them with "
                       "confidence", candidates=tried, kept=kept)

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
        becomes a pipe of its own with its run's evidence, its run is cut where it leaves it mid-way (a tee,
        recorded in doc["tees"]) and the head at its free lower end is tried as its terminal device
        (`_column_heads`); then each riser between a run and the one above it becomes a pipe with the upper run's
        evidence, and each riser standing on a run's end up to the ceiling (`drops.end_risers`) one with that
        run's. The ids made go to doc["columns"], reported whatever their size (a drop above a thin head is one from
        two points)."""
        from .drops import DropSettings, drop_columns, end_risers, riser_columns, thin_head
        from .pipes import cut_at_branches

        assert self.imap is not None
        imap, xyz = self.imap, self.scene.xyz
        s = DropSettings()
        cols = drop_columns(imap, xyz, self.doc["site"]["ceiling_z"], s=s)
        made: dict[str, str] = {}
        for col in cols:
            col["drop_id"] = None
            if len(col["drop"]) >= (2 if thin_head(xyz, col["drop"], col["head"], s) else s.min_points):
                col["drop_id"] = imap.split_off(col["run"], col["drop"])
                made[str(col["drop_id"])] = "drop"
        tees = [{"instance": col["run"], "t": col["t"], "axis": (col["axis"][0], col["axis"][1], col["axis"][4])}
                for col in cols if col["drop_id"] is not None
                and col["axis"][2] + s.tee_margin_m < col["t"] < col["axis"][3] - s.tee_margin_m]
        cut = cut_at_branches(imap, xyz, tees)
        self.doc.setdefault("tees", []).extend(c["cut_at"] for c in cut)
        if cut:
            self.trace("split_pipes", f"cut {len(cut)} runs where a drop leaves them mid-way (a tee)", cuts=cut)
        heads = [col for col in cols if len(col["head"]) >= s.min_points]
        kept, named = self._column_heads(heads, made)
        named += self._thin_heads([col for col in cols if thin_head(xyz, col["drop"], col["head"], s)], made)
        risers = riser_columns(imap, xyz, s=s, fixed=frozenset(int(k) for k in made))
        for col in risers:
            made[str(imap.split_off(col["upper"], col["points"]))] = "riser"
        for col in end_risers(imap, xyz, self.doc["site"]["ceiling_z"], s=s, fixed=frozenset(int(k) for k in made)):
            made[str(imap.split_off(col["run"], col["points"]))] = "riser"
            risers.append(col)
        self.doc["columns"] = made
        if cols:
            self.trace("drop_ends", f"{len(cols)} columns of points hang plumb below the runs: "
                       f"{sum(v == 'drop' for v in made.values())} drops cut off as pipes; the VLM named a device at "
                       f"the foot of {len(kept)} of {len(heads)}, {len(named)} too thinly scanned for it named by the "
                       "drop they end (flagged)", kept=kept, named=named, columns=made)
        if risers:
            self.trace("split_pipes", f"cut {len(risers)} risers off the runs: plumb columns of points between a run "
                       "and the one above it, where they meet seen from above, or standing on a run's end up to the "
                       "ceiling",
                       risers=[int(k) for k, v in made.items() if v == "riser"])

    def _wall_entries(self) -> None:
        """The elbow by which a run laid along a wall from its riser turns into the wall (`stubs.wall_entries`: the
        one to four scan points between the run's free end and the wall) becomes a pipe of its own with the run's
        evidence, recorded in doc["columns"] so that it is reported whatever its size."""
        from .stubs import wall_entries

        assert self.imap is not None
        made = self.doc.setdefault("columns", {})
        entries = wall_entries(self.imap, self.scene.xyz, self._site_planes())
        for e in entries:
            e["pipe"] = self.imap.split_off(e["run"], e["points"])
            made[str(e["pipe"])] = "entry"
        if entries:
            self.trace("pipe_runs", f"{len(entries)} runs laid along a wall turn into it at their free end: the "
                       "points between the end and the wall cut off as the pipe entering it",
                       entries=[{"run": e["run"], "pipe": e["pipe"], "points": len(e["points"])} for e in entries])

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

    def _thin_heads(self, cols: list[dict], made: dict[str, str]) -> list[int]:
        """Heads of one or two points at the feet of drop columns, too few for any shape descriptor (the VLM cannot
        be asked about them), are named by the drop they end (one seen over thin_drop_m at least above them, not a
        lone pair of points under a run): a sprinkler at drop_head_probability (flagged) with the evidence of the
        run the drop hangs from (its best view and mask). Returns the ids made."""
        from .lifting import Instance

        assert self.imap is not None
        imap, L = self.imap, self.loop
        out = []
        for col in cols:
            run = imap.instances.get(col["run"])
            if run is None or not run.evidence:
                continue
            seen = max(run.evidence, key=lambda e: (e.label == run.label, e.score))
            new = imap.next_id
            imap.next_id += 1
            imap.instances[new] = Instance(new, [Evidence(view=seen.view, mask=seen.mask, score=run.best_score,
                                                          label="sprinkler", probability=L.drop_head_probability,
                                                          n_points=len(col["head"]), truncated=seen.truncated)])
            imap.owner[col["head"]] = new
            made[str(new)] = "head"
            out.append(new)
        return out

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
        (`surfaces.free_clusters`: a plate no mask covered) as anything but a surface or a pipe, scan lines lying in
        one upright plate together (`_plate_strips`; so are plumb 'pipes' ending in the air, `_floating_bars`), the
        rest of a partition's plate with it (`_plate_rests`), smaller ones standing upright on their own
        (`_upright_pieces`: a panel seen edge-on) as objects, smaller ones with the doubtful pieces they touch
        (`_free_with_pieces`), then ones touching a pipe
        (`pipes.free_pieces_on_pipes`: a drop or a head every mask left out) as a pipe or a terminal device; those
        still left that hang below a level pipe run are its drops (`pipes.free_drops`)."""
        from .pipes import free_drops, free_pieces_on_pipes
        from .surfaces import FREE_ALONE_MIN, FREE_WITH_PIECES_MIN, SURFACES, free_clusters

        assert self.imap is not None
        planes = self._site_planes()
        clusters = free_clusters(self.imap, self.scene.xyz, planes, min_points=FREE_WITH_PIECES_MIN)
        tried, kept = self._candidates([c for c in clusters if len(c) >= FREE_ALONE_MIN], "free scan points",
                                       set(SURFACES) | {"pipe"})
        if tried:
            self.trace("free_pieces", f"{len(tried)} large clusters of free scan points; the VLM named {len(kept)} "
                       "with confidence", candidates=tried, kept=kept)
        self._plate_strips()
        self._floating_bars()
        self._plate_rests()
        self._upright_pieces()
        self._free_with_pieces([c for c in clusters if (self.imap.owner[c] < 0).all()])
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

    def _upright_pieces(self) -> None:
        """Free clusters too small to try alone that stand upright in one plate or bar clear of every object
        (`surfaces.upright_pieces`: a cubicle panel or a urinal screen scanned along its edge) are tried
        (`_try_once`)."""
        from .surfaces import upright_pieces

        assert self.imap is not None
        self._try_once("upright_pieces", upright_pieces(self.imap, self.scene.xyz, self._site_planes()),
                       "free scan points standing upright in one plate", "upright plates of free scan points")

    def _plate_strips(self) -> None:
        """Free clusters lying in one upright plate (`surfaces.plate_strips`: a urinal screen scanned in lines too
        far apart to link) are tried together (`_try_once`)."""
        from .surfaces import plate_strips

        assert self.imap is not None
        self._try_once("plate_strips", plate_strips(self.imap, self.scene.xyz, self._site_planes()),
                       "free scan lines lying in one upright plate",
                       "groups of free scan lines lying in one upright plate")

    def _floating_bars(self) -> None:
        """Plumb 'pipes' ending in the air at both ends and joined to no plumbing (`results.floating_pipes`) that
        lie side by side in one upright plate (`surfaces.plate_groups`: a urinal screen seen as scan lines that
        masks took one by one: lines close side by side pair up, the plate they make must be 5 cm wide RMS and may be
        1.5 cm thick RMS, a bar's points spreading across the plate's edge) are tried together
        (`_try_once`)."""
        from .results import floating_pipes
        from .surfaces import plate_groups

        assert self.imap is not None
        site = self.doc["site"]
        bars = floating_pipes(self.imap, self.scene.xyz, site["floor_z"], site["ceiling_z"])
        groups = plate_groups(self.scene.xyz, [self.imap.points_of(i) for i in sorted(bars)], rms_m=0.015,
                              min_spread_m=0.02, group_spread_m=0.05)
        self._try_once("floating_bars", groups, "plumb pipes ending in the air side by side in one upright plate",
                       "groups of plumb 'pipes' ending in the air lie side by side in one upright plate")

    def _recessed_panes(self) -> None:
        """Panes set in a wall's opening that the wall held or nobody did (`assembly.recessed_panes`) are tried
        (`_try_once`) as anything but a surface or a pipe, kept from off_surface_prob_min (behind the face, the
        wall is no likelier than a doubtful object)."""
        from .assembly import recessed_panes

        assert self.imap is not None
        site = self.doc["site"]
        self._try_once("recessed_panes", recessed_panes(self.imap, self.scene.xyz, self._walls_facing_room(),
                                                        site["floor_z"], site["ceiling_z"]),
                       "points set in a wall's opening in one band behind its face",
                       "panes set in a wall's opening", min_prob=self.loop.off_surface_prob_min)

    def _standing_windows(self) -> None:
        """Windows standing on the floor and ending short of the ceiling (`assembly.standing_windows`: a glazed door
        whose panel a mask named) are tried whole (`_try_once`) as anything but a window; the VLM's answer on the whole
        outline replaces the panel's."""
        from .assembly import standing_windows

        assert self.imap is not None
        site = self.doc["site"]
        self._try_once("standing_windows", standing_windows(self.imap, self.scene.xyz, site["floor_z"],
                                                            site["ceiling_z"]),
                       "a window standing on the floor: its whole outline", "windows standing on the floor",
                       refuse=("window",))

    def _try_once(self, memo: str, groups: list[np.ndarray], why: str, what: str, *,
                  min_prob: float | None = None, refuse: tuple[str, ...] = ()) -> None:
        """Point groups (index arrays) are tried as objects (`_candidates`) as anything but a surface, a pipe or a
        label in `refuse`, kept from min_prob (default label_prob_min), each group once (its first point and size
        recorded in doc[memo])."""
        from .surfaces import SURFACES

        asked = self.doc.setdefault(memo, [])
        new = []
        for idx in groups:
            key = f"{int(idx.min())}:{len(idx)}"
            if key not in asked:
                asked.append(key)
                new.append(idx)
        tried, kept = self._candidates(new, why, set(SURFACES) | {"pipe", *refuse}, min_prob=min_prob)
        if tried:
            floor = self.loop.label_prob_min if min_prob is None else min_prob
            self.trace("free_pieces", f"{len(tried)} {what}; the VLM named {len(kept)} from probability {floor}",
                       candidates=tried, kept=kept)

    def _plate_rests(self) -> None:
        """Free clusters continuing a partition's plate (`surfaces.plate_rests`: the rest of a cubicle side or a
        screen its mask cut short) are tried with that partition: the union is kept when the VLM names it a
        partition as surely as the partition alone (less 0.05), else both keep their points; a pair is asked
        once, a partition joined once a round (its next rest waits for the union)."""
        from .surfaces import plate_rests

        assert self.imap is not None
        imap = self.imap
        asked = self.doc.setdefault("plate_rests", [])
        hosts = [i for i, inst in imap.instances.items() if inst.label == "partition"]
        joined = []
        for host, idx in plate_rests(imap, self.scene.xyz, self._site_planes(), hosts):
            key = f"{host}:{int(idx.min())}:{len(idx)}"
            if key in asked or any(j["partition"] == host for j in joined):
                continue
            asked.append(key)
            made = self._union_as(host, np.concatenate([imap.points_of(host), idx]),
                                  "free scan points continuing a partition's plate")
            if made is not None:
                joined.append({"partition": host, "points": int(len(idx)), "instance": made})
        if joined:
            self.trace("merge_fragments", f"joined {len(joined)} free clusters to the partition whose plate they "
                       "continue: the VLM named each union a partition", joined=joined)

    def _free_with_pieces(self, clusters: list[np.ndarray]) -> None:
        """Clusters of free scan points (index arrays, those no candidate took) with the pieces they touch that
        nobody named, or named too weakly, or named a door or window without confidence (`surfaces.free_with_pieces`:
        a screen seen in strips, a door leaf in pieces, a door whose glazed panel was named window) are tried as
        anything but a surface or a pipe, kept from off_surface_prob_min (flagged below label_prob_min); a group is
        asked again only when its points changed by more than a fifth."""
        from .results import too_weak_to_report
        from .surfaces import SURFACES, free_with_pieces

        assert self.imap is not None
        L = self.loop
        weak = [i for i, inst in self.imap.instances.items() if inst.label not in SURFACES
                and (inst.label == "unknown" or too_weak_to_report(inst, L)
                     or (inst.label in ("door", "window") and not inst.confident(L.mask_score_min, L.label_prob_min)))]
        asked = self.doc.setdefault("free_with_pieces", {})
        groups = []
        for idx in free_with_pieces(self.imap, self.scene.xyz, clusters, weak):
            owners = self.imap.owner[idx]
            key = "+".join(map(str, sorted(set(owners[owners >= 0].tolist()))))
            if key in asked and abs(len(idx) - asked[key]) <= 0.2 * asked[key]:
                continue
            asked[key] = len(idx)
            groups.append(idx)
        tried, kept = self._candidates(groups, "free scan points with the doubtful pieces they touch",
                                       set(SURFACES) | {"pipe"}, min_prob=L.off_surface_prob_min)
        if tried:
            self.trace("free_pieces", f"{len(tried)} clusters of free scan points with the doubtful pieces they "
                       f"touch; the VLM named {len(kept)} from {L.off_surface_prob_min}", candidates=tried, kept=kept)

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
        that may abut; two faces of one plate (`plates.two_faces`: each face's points read as seen into a seam of
        the other) are one, and so are two pieces standing together lower than SCREEN_TOP_M and under
        SCREEN_TALL_M tall (a urinal screen, one free panel; the plates of a cubicle row stand full height). Two
        pipes on the two sides of a wall they pass through stay two pipes."""
        from .plates import PlateSettings, near_box, seam_between, two_faces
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
        if two_faces(pa, pb):
            return False
        z = np.concatenate([pa[:, 2], pb[:, 2]]) - self.doc["site"]["floor_z"]
        if z.max() < SCREEN_TOP_M and np.ptp(z) < SCREEN_TALL_M:
            return False
        rest = near_box(xyz, np.vstack([pa, pb]), PlateSettings().seam_behind_m) & (owner != a) & (owner != b)
        others = np.unique(owner[rest & (owner >= 0)])
        cutters = [xyz[self.imap.points_of(int(i))] for i in others if self.imap.instances[int(i)].label == "partition"]
        both = np.vstack([pa, pb])
        cutters += [q for q in self._hidden if near_box(q, both, PlateSettings().link_m).any()]
        return seam_between(pa, pb, context=xyz[rest], cutters=cutters)

    def _recut_runs(self) -> None:
        """Pipe instances re-cut into straight joint-to-joint runs; unknown instances that are a pipe run plus the
        surface behind it, or straight runs touching a pipe (a junction's stub, drop and head seen apart from the
        run), cut to their runs and labelled again; the runs in weakly named ones tried as pipes (`_weak_runs`)."""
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
        self._weak_runs(planes)
        runs = resegment_pipes(self.imap, self.scene.xyz, planes)
        if runs:
            self.trace("pipe_runs", f"re-cut the pipe instances' points into {len(runs)} straight runs from joint "
                       "to joint", runs=runs)
            self._relabel_doubtful_runs(runs)

    def _weak_runs(self, planes: np.ndarray) -> None:
        """Instances named too weakly to report, and doors, windows and partitions named under label_prob_min, that
        are a pipe run and the wall behind it (`pipes.run_pieces`: a riser a mask took with the wall as a doubtful
        door or partition) have their runs tried as pipes on their own points (`_candidates`, from
        label_prob_min); the rest stays with the instance. An instance is asked about again only when its points
        changed (doc["weak_runs"])."""
        from .pipes import run_pieces

        groups = []
        for _, _, idx in self._doubtful_to_ask("weak_runs", doubtful=("door", "window", "partition")):
            groups.extend(idx[r] for r in run_pieces(self.scene.xyz[idx], planes)
                          if len(r) >= self.loop.min_instance_points)
        tried, kept = self._candidates(groups, "straight runs in an instance named too weakly to report",
                                       set(self.inputs.vocabulary) - {"pipe"})
        if tried:
            self.trace("pipe_runs", f"{len(tried)} straight runs in instances named too weakly to report, with the "
                       f"wall behind them; the VLM named {len(kept)} a pipe", candidates=tried, kept=kept)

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
        was a pipe is 'unknown'); only a terminal device, a basin or a urinal of URINAL_MIN_POINTS or more named
        with confidence is taken (the other confident answers on such leftovers, window or light, and urinals on
        fewer points, were mostly pieces of one). Instances other than pipes whose label is too weak to report are
        asked again too, and the answer taken only when it names the same label with confidence (a partition named
        with 0.58 from a mask over it and more, 0.97 on its own points). An instance is asked again only when its
        points changed by more than a fifth."""
        from .results import too_weak_to_report

        assert self.imap is not None
        L = self.loop
        asked = self.doc.setdefault("unknowns_relabelled", {})
        ask = []
        counts = np.bincount(self.imap.owner[self.imap.owner >= 0], minlength=self.imap.next_id)
        for inst in self.imap.instances.values():
            n = int(counts[inst.id])
            weak = inst.label not in ("unknown", "pipe") and too_weak_to_report(inst, L)
            if not (inst.label == "unknown" or weak) or n < L.min_instance_points:
                continue
            before = asked.get(str(inst.id))
            if before is not None and abs(n - before) <= 0.2 * before:
                continue
            ask.append(inst.id)
            asked[str(inst.id)] = n
        if not ask:
            return
        n_before = {i: len(self.imap.instances[i].evidence) for i in ask}
        was = {i: self.imap.instances[i].label for i in ask}
        for g in self._relabel(ask, "instances nobody named or named too weakly, on their own points against the "
                               "pipes known now"):
            first = was[g["instance"]]
            urinal = g["label"] == "urinal" and asked[str(g["instance"])] >= URINAL_MIN_POINTS
            wanted = g["label"] in (*DEVICES, "basin") or urinal if first == "unknown" else g["label"] == first
            if not (wanted and g["probability"] >= L.label_prob_min):
                inst = self.imap.instances[g["instance"]]
                inst.evidence = inst.evidence[:n_before[inst.id]]
                view = next(v for v in self.doc["views"] if v["id"] == g["view"])
                view["masks"][g["mask"]]["decision"] = (
                    "answer not taken: only a device or a basin named with confidence is" if first == "unknown"
                    else "answer not taken: only the same label named with confidence is")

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

