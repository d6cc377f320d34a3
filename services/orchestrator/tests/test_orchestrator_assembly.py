"""Window, door and luminaire assembly on constructed scan points: frame pieces in the window's plane and outline
join the window, a pipe crossing in front of it and a door beside it do not; a window takes its sill, head and jamb
bars but not a pipe passing it nor the wall below it; a window standing on the floor is tried again; a door takes
its handle and vision panel; a luminaire takes its edge strip."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.assembly import assemble
from asbuilt.orchestrator.lifting import Evidence, InstanceMap

RNG = np.random.default_rng(4)


def _bar(a, b, n=60, noise=0.004):
    t = np.linspace(0, 1, n)[:, None]
    return np.asarray(a, float) + t * (np.asarray(b, float) - np.asarray(a, float)) + RNG.normal(0, noise, (n, 3))


def _map(parts):
    """Points, an InstanceMap with one observed instance per (points, label) part, and the instance ids."""
    pts = np.vstack([p for p, _ in parts])
    imap = InstanceMap(len(pts))
    start, ids = 0, []
    for k, (p, lab) in enumerate(parts):
        idx = np.arange(start, start + len(p))
        ids.append(imap.add_observation(idx, Evidence(k, 0, 0.9, lab, 0.95, len(p)))[0])
        start += len(p)
    return pts, imap, ids


def test_frame_pieces_join_their_window_and_a_crossing_pipe_and_a_door_stay():
    window = np.vstack([_bar([1.0, 0.0, 1.0], [2.0, 0.0, 1.0]), _bar([1.0, 0.0, 2.0], [2.0, 0.0, 2.0])])
    mullion = _bar([1.5, 0.01, 1.05], [1.5, 0.01, 1.95])
    jamb = _bar([1.02, -0.01, 1.05], [1.02, -0.01, 1.95])
    pipe = _bar([0.0, 0.05, 1.5], [3.0, 0.05, 1.5], n=150)
    door = np.vstack([_bar([2.3, 0.0, 0.0], [2.3, 0.0, 2.0]), _bar([3.1, 0.0, 0.0], [3.1, 0.0, 2.0])])
    parts = [(window, "window"), (mullion, "pipe"), (jamb, "unknown"), (pipe, "pipe"), (door, "door")]
    pts, imap, ids = _map(parts)
    joined = assemble(imap, pts, "window")
    assert sorted(o for _, o in joined) == sorted([ids[1], ids[2]])
    assert imap.instances[ids[0]].label == "window"
    assert len(imap.points_of(ids[0])) == len(window) + len(mullion) + len(jamb)
    assert ids[3] in imap.instances and ids[4] in imap.instances


def test_a_door_takes_its_handle_and_vision_panel_and_leaves_the_window_beside_it():
    leaf = np.vstack([_bar([0.0, 0.0, z], [0.9, 0.0, z], n=40) for z in np.linspace(0.0, 2.0, 11)])
    handle = RNG.normal(0, 0.01, (20, 3)) + [0.8, 0.05, 1.0]
    panel = np.vstack([_bar([0.3, 0.0, z], [0.6, 0.0, z], n=15) for z in (1.3, 1.5, 1.7)])
    window = np.vstack([_bar([1.5, 0.0, z], [2.5, 0.0, z]) for z in (1.0, 2.0)])
    parts = [(leaf, "door"), (handle, "valve"), (panel, "window"), (window, "window")]
    pts, imap, ids = _map(parts)
    joined = assemble(imap, pts, "door")
    assert sorted(o for _, o in joined) == sorted([ids[1], ids[2]])
    assert imap.instances[ids[0]].label == "door" and ids[3] in imap.instances


def test_a_window_takes_the_pane_beside_it_and_its_deep_reveal_but_not_a_far_pane_or_a_wall_strip():
    def pane(x0, x1, y=0.0):
        return np.vstack([_bar([x0, y, z], [x1, y, z], n=30) for z in np.linspace(1.0, 2.0, 8)])

    def reveal(x):
        return np.vstack([_bar([x, y, 1.0], [x, y, 2.0], n=20) for y in np.linspace(-0.2, 0.0, 5)])

    left, right = np.vstack([pane(1.0, 1.6), reveal(0.98)]), pane(1.62, 2.2)
    far = pane(3.0, 3.6)
    strip = np.vstack([_bar([x, 0.0, 0.2], [x, 0.0, 2.6], n=40) for x in np.linspace(2.3, 5.5, 12)])
    parts = [(left, "window"), (right, "unknown"), (reveal(2.22), "unknown"), (far, "unknown"), (strip, "unknown")]
    pts, imap, ids = _map(parts)
    joined = assemble(imap, pts, "window")
    assert sorted(o for _, o in joined) == sorted([ids[1], ids[2]])
    assert ids[3] in imap.instances and ids[4] in imap.instances


def test_a_window_does_not_take_the_wall_patch_below_it_down_to_the_floor():
    window = np.vstack([_bar([1.0, 0.0, z], [2.2, 0.0, z], n=40) for z in np.linspace(1.0, 2.0, 8)])
    below = np.vstack([_bar([0.6, 0.0, z], [2.6, 0.0, z], n=50) for z in np.linspace(0.0, 1.0, 12)])
    beside = np.vstack([_bar([2.22, 0.0, z], [2.9, 0.0, z], n=20) for z in np.linspace(1.05, 1.95, 8)])
    pts, imap, ids = _map([(window, "window"), (below, "unknown"), (beside, "unknown")])
    assert assemble(imap, pts, "window") == [(ids[0], ids[2])]
    assert ids[1] in imap.instances


def test_a_pane_beside_the_window_that_the_vlm_named_only_weakly_is_taken_as_unknown():
    def pane(x0, x1):
        return np.vstack([_bar([x0, 0.0, z], [x1, 0.0, z], n=30) for z in np.linspace(1.0, 2.0, 8)])

    left, right = pane(1.0, 1.6), pane(1.62, 2.2)
    pts = np.vstack([left, right])
    imap = InstanceMap(len(pts))
    host, _ = imap.add_observation(np.arange(len(left)), Evidence(0, 0, 0.9, "window", 0.97, len(left)))
    weak, _ = imap.add_observation(np.arange(len(left), len(pts)), Evidence(1, 0, 0.4, "urinal", 0.39, len(right)))
    assert assemble(imap, pts, "window", weak_below=0.6) == [(host, weak)]
    imap2 = InstanceMap(len(pts))
    imap2.add_observation(np.arange(len(left)), Evidence(0, 0, 0.9, "window", 0.97, len(left)))
    imap2.add_observation(np.arange(len(left), len(pts)), Evidence(1, 0, 0.9, "urinal", 0.95, len(right)))
    assert assemble(imap2, pts, "window", weak_below=0.6) == []


def test_a_window_gives_the_wall_face_around_its_opening_back_to_the_wall():
    from asbuilt.orchestrator.assembly import trim_to_opening

    g = np.arange(0.0, 1.0, 0.05)
    pane = np.array([[1.0 + x, -0.15, 1.0 + z] for x in g for z in g])          # glazing 15 cm into the wall
    face_in = np.array([[1.0 + x, 0.0, 1.0] for x in g])                          # the sill's edge on the face
    face_out = np.array([[x, 0.0, 1.0 + z] for x in np.arange(2.5, 2.95, 0.05) for z in g])
    wall = np.array([[x, 0.0, z] for x in np.arange(3.0, 4.0, 0.05) for z in np.arange(0.0, 2.5, 0.1)])
    pts = np.vstack([pane, face_in, face_out, wall])
    imap = InstanceMap(len(pts))
    n_win = len(pane) + len(face_in) + len(face_out)
    win, _ = imap.add_observation(np.arange(n_win), Evidence(0, 0, 0.9, "window", 0.95, n_win))
    w, _ = imap.add_observation(np.arange(n_win, len(pts)), Evidence(0, 1, 0.9, "wall", 0.95, len(wall)))
    got = trim_to_opening(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]), reach_m=0.6)
    assert got == {win: len(face_out)}
    assert (imap.owner[len(pane) + len(face_in):n_win] == w).all()
    assert (imap.owner[: len(pane) + len(face_in)] == win).all()



def test_a_window_takes_the_sparse_pane_a_wall_held_in_its_opening_but_not_the_face_or_a_pipe_in_front():
    from asbuilt.orchestrator.assembly import facing_room, fill_opening

    g = np.arange(0.0, 1.0, 0.05)
    seen = np.array([[1.0 + x, -0.13, 1.0 + z] for x in g[:6] for z in g])       # the pane part a mask named
    held = np.array([[1.0 + x, -0.13, 1.0 + z] for x in g[6:] for z in g[::2]])  # sparse glazing the wall took
    held = held[RNG.permutation(len(held))[: len(held) * 2 // 3]]
    face = np.array([[x, 0.0, z] for x in np.arange(0.0, 3.0, 0.05) for z in np.arange(0.0, 2.5, 0.1)])
    pipe = np.array([[1.5, 0.08, z] for z in np.arange(0.2, 2.4, 0.02)])          # a riser in front of it
    floor = np.array([[x, y, 0.0] for x in np.arange(0.0, 3.0, 0.1) for y in np.arange(0.1, 3.0, 0.1)])
    pts = np.vstack([seen, held, face, pipe, floor])
    n_wall = len(pts) - len(floor)
    for sign in (1.0, -1.0):
        imap = InstanceMap(len(pts))
        win, _ = imap.add_observation(np.arange(len(seen)), Evidence(0, 0, 0.9, "window", 0.95, len(seen)))
        rest = np.arange(len(seen), n_wall)
        w, _ = imap.add_observation(rest, Evidence(0, 1, 0.9, "wall", 0.95, len(rest)))
        imap.add_observation(np.arange(n_wall, len(pts)), Evidence(0, 2, 0.9, "floor", 0.95, len(floor)))
        walls = facing_room(sign * np.array([[0.0, 1.0, 0.0, 0.0]]), pts)
        assert fill_opening(imap, pts, walls) == {win: len(held)}
        assert (imap.owner[: len(seen) + len(held)] == win).all()
        assert (imap.owner[len(seen) + len(held):n_wall] == w).all(), "the wall face and the riser in front stay"


def test_a_plane_set_back_in_the_wall_takes_no_wall_face_in_front_of_it():
    from asbuilt.orchestrator.assembly import facing_room, fill_opening

    leaf = np.array([[1.0 + x, -0.05, z] for x in np.arange(0.0, 0.9, 0.03) for z in np.arange(0.0, 2.1, 0.03)])
    face = np.array([[x, 0.0, z] for x in np.arange(0.0, 3.0, 0.03) for z in np.arange(0.0, 2.5, 0.03)
                     if not 0.97 < x < 1.93 or z > 2.13])
    floor = np.array([[x, y, 0.0] for x in np.arange(0.0, 3.0, 0.1) for y in np.arange(0.1, 3.0, 0.1)])
    pts = np.vstack([leaf, face, floor])
    walls = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.05]])
    assert (facing_room(walls, pts)[:, 1] > 0).all(), "both planes face the room (+y)"
    imap = InstanceMap(len(pts))
    named, _ = imap.add_observation(np.arange(len(leaf)), Evidence(0, 0, 0.9, "window", 0.95, len(leaf)))
    w, _ = imap.add_observation(np.arange(len(leaf), len(leaf) + len(face)), Evidence(0, 1, 0.9, "wall", 0.95, 1))
    assert fill_opening(imap, pts, facing_room(walls, pts)) == {}
    assert (imap.owner[len(leaf):len(leaf) + len(face)] == w).all()


def test_a_pane_set_in_its_opening_is_a_recessed_pane_but_a_door_leaf_or_a_wall_end_is_not():
    from asbuilt.orchestrator.assembly import recessed_panes

    g = np.arange(0.0, 1.0, 0.06)
    pane = np.array([[1.0 + x, -0.11, 1.4 + 0.7 * z] for x in g for z in g[::2]])       # glazing 11 cm in
    leaf = np.array([[2.5 + 0.9 * x, -0.05, 2.0 * z] for x in g for z in g])           # a door leaf 5 cm in
    end = np.array([[4.0, -d, 0.5 + 2.0 * z] for d in np.arange(0.05, 0.28, 0.03) for z in g])  # a wall's end
    face = np.array([[x, 0.0, z] for x in np.arange(0.0, 4.5, 0.05) for z in np.arange(0.0, 2.6, 0.1)])
    floor = np.array([[x, y, 0.0] for x in np.arange(0.0, 4.5, 0.1) for y in np.arange(0.1, 3.0, 0.1)])
    pts = np.vstack([pane, leaf, end, face, floor])
    n_wall = len(pts) - len(floor)
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(pane), n_wall), Evidence(0, 1, 0.9, "wall", 0.95, n_wall - len(pane)))
    imap.add_observation(np.arange(n_wall, len(pts)), Evidence(0, 2, 0.9, "floor", 0.95, len(floor)))
    got = recessed_panes(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]), 0.0, 2.6)
    assert [sorted(c.tolist()) for c in got] == [list(range(len(pane)))], "the pane nobody held; wall held the rest"
    imap.add_observation(np.arange(len(pane)), Evidence(0, 3, 0.9, "window", 0.95, len(pane)))
    assert recessed_panes(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]), 0.0, 2.6) == [], "a named pane is no candidate"
    sparse = np.array([[1.0 + x, -0.11 + 0.01 * z, 1.5 + z] for x in np.arange(0.0, 1.0, 0.2)
                       for z in np.arange(0.0, 0.7, 0.2)])                                    # glazing seen at a slant
    pts = np.vstack([sparse, face])
    imap = InstanceMap(len(pts))
    imap.add_observation(np.arange(len(sparse), len(pts)), Evidence(0, 1, 0.9, "wall", 0.95, len(face)))
    got = recessed_panes(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]), 0.0, 2.6)
    assert [sorted(c.tolist()) for c in got] == [list(range(len(sparse)))], "a point every 20 cm is one pane"


def test_a_window_standing_on_the_floor_is_tried_again_but_one_over_a_sill_or_glazing_to_the_ceiling_is_not():
    from asbuilt.orchestrator.assembly import standing_windows

    def plate(x0, z0, z1):
        return np.array([[x0 + x, -0.06, z] for x in np.arange(0.0, 0.9, 0.05) for z in np.arange(z0, z1, 0.05)])

    glazed_door = plate(0.5, 0.02, 2.05)
    over_sill = plate(2.0, 0.9, 2.1)
    full_height = plate(3.5, 0.02, 2.6)
    small = plate(5.0, 0.02, 0.2)[:20]
    pts, imap, ids = _map([(glazed_door, "window"), (over_sill, "window"), (full_height, "window"), (small, "window"),
                           (plate(6.5, 0.02, 2.05), "door")])
    got = standing_windows(imap, pts, 0.0, 2.7)
    assert [sorted(c.tolist()) for c in got] == [imap.points_of(ids[0]).tolist()]


def test_a_door_keeps_its_leaf_and_frame_and_gives_the_wall_face_beyond_them_back():
    from asbuilt.orchestrator.assembly import trim_to_opening

    g = np.arange(0.0, 1.0, 0.05)
    leaf = np.array([[1.0 + x, -0.05, 2.0 * z] for x in g for z in g])             # leaf 5 cm into the wall
    frame = np.array([[0.96, 0.0, 2.0 * z] for z in g])                            # architrave on the face
    beyond = np.array([[x, 0.0, 2.0 * z] for x in np.arange(0.3, 0.7, 0.05) for z in g])
    pts = np.vstack([leaf, frame, beyond])
    imap = InstanceMap(len(pts))
    door, _ = imap.add_observation(np.arange(len(pts)), Evidence(0, 0, 0.9, "door", 0.95, len(pts)))
    got = trim_to_opening(imap, pts, np.array([[0.0, 1.0, 0.0, 0.0]]), label="door", grow_m=0.1)
    assert got == {door: len(beyond)}
    assert (imap.owner[: len(leaf) + len(frame)] == door).all() and (imap.owner[len(leaf) + len(frame):] == -1).all()

def test_a_luminaire_takes_its_edge_strip_but_not_a_pipe_run_along_the_ceiling_or_one_hanging_below():
    def panel(x0, x1, y0, y1, z=2.7):
        return np.vstack([_bar([x0, y, z], [x1, y, z], n=30, noise=0.002) for y in np.linspace(y0, y1, 10)])

    light = panel(1.0, 1.6, 1.0, 1.6)
    strip = _bar([1.0, 1.63, 2.69], [1.6, 1.63, 2.69], n=40, noise=0.002)
    run = _bar([0.0, 0.97, 2.68], [3.0, 0.97, 2.68], n=150, noise=0.002)
    below = _bar([1.0, 1.3, 2.55], [1.6, 1.3, 2.55], n=40, noise=0.002)
    pts, imap, ids = _map([(light, "light"), (strip, "pipe"), (run, "pipe"), (below, "pipe")])
    assert assemble(imap, pts, "light") == [(ids[0], ids[1])]
    assert len(imap.points_of(ids[0])) == len(light) + len(strip)
    assert ids[2] in imap.instances and ids[3] in imap.instances


def test_a_window_takes_its_sill_and_head_bars_but_not_a_pipe_passing_it_or_a_riser_in_front():
    from asbuilt.orchestrator.assembly import join_trims

    pane = np.vstack([_bar([1.0, 0.0, z], [2.0, 0.0, z], n=40) for z in np.linspace(1.0, 2.0, 9)])
    sill = _bar([1.0, 0.06, 0.93], [1.95, 0.06, 0.93], n=40)
    head = _bar([1.1, -0.12, 2.08], [1.9, -0.12, 2.08], n=30)
    jamb = _bar([2.06, -0.05, 1.05], [2.06, -0.05, 1.9], n=30)
    run = _bar([0.0, 0.06, 2.05], [4.0, 0.06, 2.05], n=160)
    riser = _bar([1.5, 0.07, 0.0], [1.5, 0.07, 2.6], n=100)
    shelf = _bar([1.1, 0.4, 0.93], [1.9, 0.4, 0.93], n=30)
    parts = [(pane, "window"), (sill, "pipe"), (head, "unknown"), (jamb, "pipe"), (run, "pipe"), (riser, "pipe"),
             (shelf, "pipe")]
    pts, imap, ids = _map(parts)
    joined = join_trims(imap, pts)
    assert sorted(o for _, o in joined) == sorted(ids[1:4])
    assert len(imap.points_of(ids[0])) == len(pane) + len(sill) + len(head) + len(jamb)
    assert all(i in imap.instances for i in ids[4:])
