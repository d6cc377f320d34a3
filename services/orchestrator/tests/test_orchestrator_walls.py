"""Walls and pipes through them on constructed scan points: the block's wall planes, a thinly scanned one among
them, and the stretch each is scanned along; a run cut where a wall stands around it, not at a plane a ceiling
alone spans, and kept apart there by the steps that join pipe pieces."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.lifting import Evidence, InstanceMap
from asbuilt.orchestrator.loop import site_walls, wall_spans, walls_beside
from asbuilt.orchestrator.pipes import absorb_pipe_pieces, grow_along_axes
from asbuilt.orchestrator.walls import cut_at_walls, wall_crossings

RNG = np.random.default_rng(11)
WALL_X0, WALL_X1 = 3.0, 3.14
WALLS = np.array([[1.0, 0.0, 0.0, -WALL_X0], [-1.0, 0.0, 0.0, WALL_X1]])


def _pipe(x0, x1, *, y=0.2, z=2.3, r=0.03, step=0.02):
    """Scan points on the near half of a horizontal pipe along x from x0 to x1 (metres)."""
    t = np.arange(x0, x1, step)
    ang = np.linspace(-np.pi / 2, np.pi / 2, 5)
    tt, aa = np.meshgrid(t, ang)
    pts = np.c_[tt.ravel(), y - r * np.cos(aa).ravel(), z + r * np.sin(aa).ravel()]
    return pts + RNG.normal(0, 0.003, pts.shape)


def _wall_faces(height=2.8, hole_r=0.06, at=(0.2, 2.3)):
    """Both faces of a wall between x = 3.0 and 3.14, floor to `height`, with the hole the pipe passes through."""
    out = []
    for x in (WALL_X0, WALL_X1):
        yz = np.c_[RNG.uniform(0.0, 1.0, 1500), RNG.uniform(0.0, height, 1500)]
        yz = yz[np.linalg.norm(yz - np.asarray(at), axis=1) > hole_r]
        out.append(np.c_[np.full(len(yz), x) + RNG.normal(0, 0.003, len(yz)), yz])
    return np.vstack(out)


def _scene(height=2.8):
    west, east, faces = _pipe(1.0, WALL_X0), _pipe(WALL_X1, 3.6), _wall_faces(height)
    pts = np.vstack([west, east, faces])
    return pts, len(west), len(east)


def test_a_pipe_through_a_wall_is_cut_into_a_pipe_on_each_side():
    pts, nw, ne = _scene()
    imap = InstanceMap(len(pts))
    pipe, _ = imap.add_observation(np.arange(nw + ne), Evidence(0, 0, 0.9, "pipe", 0.95, nw + ne))
    imap.add_observation(np.arange(nw + ne, len(pts)), Evidence(0, 1, 0.9, "wall", 0.95, len(pts) - nw - ne))
    cut = cut_at_walls(imap, pts, WALLS)
    assert len(cut) == 1 and cut[0]["pipe"] == pipe and cut[0]["points"] == ne
    assert (imap.owner[:nw] == pipe).all() and (imap.owner[nw:nw + ne] == cut[0]["piece"]).all()
    assert imap.instances[cut[0]["piece"]].label == "pipe"
    assert abs(cut[0]["at"][0] - 0.5 * (WALL_X0 + WALL_X1)) < 0.02, "one cut, inside the wall"


def test_a_plane_with_no_wall_face_below_the_pipe_cuts_nothing():
    pts, nw, ne = _scene(height=2.0)
    ceiling = np.c_[RNG.uniform(2.9, 3.2, 400), RNG.uniform(0.0, 1.0, 400), np.full(400, 2.45)]
    pts = np.vstack([pts, ceiling])
    imap = InstanceMap(len(pts))
    pipe, _ = imap.add_observation(np.arange(nw + ne), Evidence(0, 0, 0.9, "pipe", 0.95, nw + ne))
    assert wall_crossings(pts, WALLS, np.array([2.0, 0.2, 2.3]), np.array([3.5, 0.2, 2.3]), 0.03) == []
    assert cut_at_walls(imap, pts, WALLS) == [] and (imap.owner[:nw + ne] == pipe).all()


def test_a_small_piece_beyond_a_wall_stays_a_pipe_of_its_own():
    west, east, faces = _pipe(1.0, WALL_X0), _pipe(WALL_X1, 3.19), _wall_faces()
    pts = np.vstack([west, east, faces])
    imap = InstanceMap(len(pts))
    run, _ = imap.add_observation(np.arange(len(west)), Evidence(0, 0, 0.9, "pipe", 0.95, len(west)))
    piece, _ = imap.add_observation(np.arange(len(west), len(west) + len(east)),
                                    Evidence(1, 0, 0.9, "pipe", 0.95, len(east)))
    assert len(east) < 30
    assert absorb_pipe_pieces(imap, pts, walls=WALLS) == []
    assert absorb_pipe_pieces(imap, pts) == [(run, piece)], "without the wall the piece is a stretch of the run"


def test_a_run_does_not_grow_through_a_wall_onto_the_pipe_beyond_it():
    pts, nw, ne = _scene()
    imap = InstanceMap(len(pts))
    run, _ = imap.add_observation(np.arange(nw), Evidence(0, 0, 0.9, "pipe", 0.95, nw))
    planes = np.vstack([WALLS, [[0.0, 0.0, 1.0, 0.0]]])
    grow_along_axes(imap, pts, planes)
    assert (imap.owner[nw:nw + ne] < 0).all(), "the pipe beyond the wall is left to be found as its own"
    bare = InstanceMap(nw + ne)
    run, _ = bare.add_observation(np.arange(nw), Evidence(0, 0, 0.9, "pipe", 0.95, nw))
    grow_along_axes(bare, pts[:nw + ne], planes)
    assert (bare.owner[nw:] == run).mean() > 0.9, "with no wall standing there the run takes its own axis"


def _rect(n, x, y, z):
    """n points uniform in the box spanned by the (lo, hi) ranges x, y, z (metres): a plane where one is flat."""
    return np.c_[RNG.uniform(*x, n), RNG.uniform(*y, n), RNG.uniform(*z, n)]


def test_a_wall_its_windows_leave_few_points_on_is_a_wall_but_cubicle_fronts_and_a_leaf_beside_a_wall_are_not():
    h = 2.8
    room = [_rect(16000, (0, 6), (0, 4), (0, 0)), _rect(16000, (0, 6), (0, 4), (h, h)),
            _rect(4000, (0, 6), (0, 0), (0, h)), _rect(4000, (0, 6), (4, 4), (0, h)),
            _rect(4000, (6, 6), (0, 4), (0, h))]
    thin = _rect(700, (0, 0), (0, 4), (0, h))
    fronts = _rect(600, (1, 4), (2.5, 2.5), (0.15, 2.05))
    leaf = _rect(500, (1, 2), (0.11, 0.11), (0.0, 2.05))
    walls = np.asarray(site_walls(np.vstack(room + [thin, fronts, leaf])), float)
    assert len(walls) == 3, "without floor and ceiling heights only well-scanned planes are walls"
    walls = np.asarray(site_walls(np.vstack(room + [thin, fronts, leaf]), 0.0, h), float)
    assert len(walls) == 4
    assert any(abs(w[0]) > 0.99 and abs(w[3]) < 0.05 for w in walls), "the wall at x = 0"
    assert not any(abs(w[1]) > 0.99 and 0.05 < abs(w[3]) < 3.9 for w in walls), "fronts at y = 2.5, leaf at 0.11"
    hidden = _rect(300, (0, 0), (0, 4), (0, h))
    walls = np.asarray(site_walls(np.vstack(room + [hidden, fronts, leaf]), 0.0, h), float)
    assert any(abs(w[0]) > 0.99 and abs(w[3]) < 0.05 for w in walls), \
        "a wall that holds under 1% of the block (hidden behind cubicles of a large block) is still a wall"


def test_a_well_scanned_row_of_cubicle_fronts_below_the_ceiling_is_not_a_wall_but_a_wall_with_windows_is():
    rng = np.random.default_rng(5)
    h = 2.7
    room = [rng.uniform((0, 0, 0), (6, 4, 0), (16000, 3)), rng.uniform((0, 0, h), (6, 4, h), (16000, 3)),
            rng.uniform((0, 0, 0), (6, 0, h), (4000, 3)), rng.uniform((6, 0, 0), (6, 4, h), (4000, 3))]
    glazed = rng.uniform((0, 4, 0), (6, 4, h), (4000, 3))
    glazed = glazed[~((glazed[:, 2] > 0.9) & (glazed[:, 2] < 2.2) & (np.abs(glazed[:, 0] % 2 - 1) < 0.7))]
    fronts = rng.uniform((1, 2.5, 0.15), (5, 2.5, 2.05), (4000, 3))
    pts = np.vstack(room + [glazed, fronts])
    assert any(abs(w[1]) > 0.99 and 2.4 < abs(w[3]) < 2.6 for w in site_walls(pts)), \
        "without the heights a plane holding over 2% of the block is a wall"
    walls = site_walls(pts, 0.0, h)
    assert not any(abs(w[1]) > 0.99 and 2.4 < abs(w[3]) < 2.6 for w in walls), "the fronts stand below the ceiling"
    assert any(abs(w[1]) > 0.99 and abs(w[3]) > 3.9 for w in walls), "the glazed wall reaches the ceiling"


def test_the_far_face_of_a_wall_between_two_rooms_is_a_wall_but_a_leaf_beside_a_wall_is_not():
    h = 3.0
    rooms = [_rect(20000, (0, 9.9), (0, 4), (0, 0)), _rect(20000, (0, 9.9), (0, 4), (h, h)),
             _rect(4000, (0, 9.9), (0, 0), (0, h)), _rect(4000, (0, 9.9), (4, 4), (0, h)),
             _rect(4000, (0, 0), (0, 4), (0, h)), _rect(4000, (9.9, 9.9), (0, 4), (0, h)),
             _rect(4000, (5.0, 5.0), (0, 4), (0, h))]
    far_face = _rect(900, (5.12, 5.12), (0, 4), (0, h))
    leaf = _rect(900, (9.78, 9.78), (1, 1.9), (0.0, 2.05))
    walls = np.asarray(site_walls(np.vstack(rooms + [far_face, leaf]), 0.0, h), float)
    at = sorted(round(abs(float(w[3])), 2) for w in walls if abs(w[0]) > 0.99)
    assert at == [0.0, 5.0, 5.12, 9.9], at


def test_a_row_of_fronts_spans_its_room_only_and_a_plate_past_it_is_not_set_into_it():
    h = 2.6
    block = [_rect(30000, (0, 12), (0, 5), (0, 0)), _rect(30000, (0, 12), (0, 5), (h, h)),
             _rect(6000, (0, 12), (0, 0), (0, h)), _rect(6000, (0, 12), (5, 5), (0, h)),
             _rect(3000, (0, 0), (0, 5), (0, h)), _rect(3000, (6, 6), (0, 5), (0, h)),
             _rect(3000, (12, 12), (0, 5), (0, h))]
    fronts = _rect(4000, (6.5, 11.5), (3.9, 3.9), (0.15, 2.0))
    walls = np.array([[0, 1, 0, 0], [0, 1, 0, -5], [1, 0, 0, 0], [1, 0, 0, -6], [1, 0, 0, -12], [0, 1, 0, -3.9]], float)
    spans = wall_spans(np.vstack(block + [fronts]), walls, 0.0, h)
    lo, hi = sorted(spans[-1])
    assert 6.4 < abs(lo) < 6.7 and 11.3 < abs(hi) < 11.6, f"the fronts' row, not the walls across: {spans[-1]}"
    assert abs(spans[0][1] - spans[0][0]) > 11.5, "a wall along the whole block spans it"
    plate = _rect(300, (1.0, 2.0), (3.99, 3.99), (0.15, 2.0))
    beside = walls_beside(walls, spans, plate)
    assert not any(np.allclose(w, walls[-1]) for w in beside), "the plate in the other room stands clear of the row"
    assert any(np.allclose(w, walls[1]) for w in beside) and len(beside) == len(walls) - 1
    assert len(walls_beside(walls, spans, _rect(300, (8.0, 9.0), (3.99, 3.99), (0.15, 2.0)))) == len(walls)
    assert len(walls_beside(walls, None, plate)) == len(walls), "a job planned without spans keeps every wall"
