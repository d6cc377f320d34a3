"""Initial stations that reach every room, ceiling looks that span the block under their cap, and operation
cameras that see their target past the walls of the scan."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.lifting import Similarity
from asbuilt.orchestrator.planning import ceiling_looks, free_stations, initial_looks, visible_cells
from asbuilt.orchestrator.sightlines import Occupancy, clear_eye


def _wall(rng, x0, x1, y0, y1, n, z1=2.6):
    return np.c_[rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(0.0, z1, n)]


def _two_rooms(rng):
    """A 6 x 4 m room with a pillar in its middle beside a 2.6 x 4 m room, one wall between them (no door)."""
    parts = [
        _wall(rng, 0.0, 8.8, -0.05, 0.0, 20000), _wall(rng, 0.0, 8.8, 4.0, 4.05, 20000),
        _wall(rng, -0.05, 0.0, 0.0, 4.0, 8000), _wall(rng, 8.8, 8.85, 0.0, 4.0, 8000),
        _wall(rng, 6.0, 6.2, 0.0, 4.0, 8000), _wall(rng, 2.9, 3.1, 1.9, 2.1, 2000),
        np.c_[rng.uniform(0, 8.8, 30000), rng.uniform(0, 4, 30000), np.zeros(30000)],
        np.c_[rng.uniform(0, 8.8, 30000), rng.uniform(0, 4, 30000), np.full(30000, 2.6)],
    ]
    return np.concatenate(parts)


def test_visible_cells_stop_at_a_wall():
    occ = np.zeros((40, 20), bool)
    occ[20, :] = True
    seen = visible_cells(occ, (5, 10), 100)
    assert seen[:20].all(), "the whole free half is in sight"
    assert seen[20].all(), "the wall's own cells are seen"
    assert not seen[21:].any(), "nothing behind the wall"


def test_second_station_goes_to_the_room_the_first_cannot_see():
    rng = np.random.default_rng(3)
    xyz = _two_rooms(rng)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    stations = free_stations(xyz, lo, hi, 1.4, max_stations=2)
    assert len(stations) == 2
    xs = sorted(float(s[0][0]) for s in stations)
    assert xs[0] < 6.0 < 6.2 < xs[1], f"one station per room, got x = {xs}"
    one_room = xyz[xyz[:, 0] < 6.0]
    alone = free_stations(one_room, one_room.min(axis=0), one_room.max(axis=0), 1.4, max_stations=2)
    assert len(alone) == 2, "with every room served, a second station still goes to the same room's other side"
    assert abs(float(alone[0][0][0]) - float(alone[1][0][0])) > 2.0


def test_every_room_of_a_row_of_three_gets_a_station_past_the_cap_but_a_gap_behind_fronts_does_not():
    rng = np.random.default_rng(6)
    parts = [_wall(rng, 0.0, 12.5, -0.05, 0.0, 30000), _wall(rng, 0.0, 12.5, 5.0, 5.05, 30000),
             _wall(rng, -0.05, 0.0, 0.0, 5.0, 8000), _wall(rng, 12.5, 12.55, 0.0, 5.0, 8000),
             _wall(rng, 6.0, 6.1, 0.0, 5.0, 8000), _wall(rng, 9.4, 9.5, 0.0, 5.0, 8000),
             _wall(rng, 0.0, 6.0, 3.2, 3.22, 6000, z1=2.0),
             np.c_[rng.uniform(0, 12.5, 40000), rng.uniform(0, 5, 40000), np.zeros(40000)]]
    xyz = np.concatenate(parts)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    stations = free_stations(xyz, lo, hi, 1.4, max_stations=2)
    eyes = sorted(np.round(s[0][:2], 1).tolist() for s in stations)
    assert len(stations) == 3, f"one station per room, none in the 1.8 m behind the row of fronts: {eyes}"
    assert eyes[0][0] < 6.0 and 6.1 < eyes[1][0] < 9.4 and eyes[2][0] > 9.5 and eyes[0][1] < 3.2, eyes
    assert len(free_stations(xyz, lo, hi, 1.4, max_stations=2, room_clearance_m=0.6)) == 4, \
        "the gap behind the fronts is an unseen open area; only its clearance keeps it from being a room"
    assert len(free_stations(xyz, lo, hi, 1.4, max_stations=2, max_rooms=2)) == 2


def test_ceiling_looks_spread_over_the_whole_block_under_their_cap():
    rng = np.random.default_rng(4)
    floor = np.c_[rng.uniform(0, 16, 40000), rng.uniform(0, 4, 40000), np.zeros(40000)]
    ceil = np.c_[rng.uniform(0, 16, 40000), rng.uniform(0, 4, 40000), np.full(40000, 3.0)]
    xyz = np.concatenate([floor, ceil])
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    cams, info = ceiling_looks(xyz, lo, hi, 0.0, 3.0, Similarity.identity(), 320, 240, 90.0, max_looks=4)
    assert 2 <= len(cams) <= 4
    xs = [i["eye"][0] for i in info]
    assert max(xs) > 11.0 and min(xs) < 5.0, f"the looks reach both ends of the block: {xs}"


def test_clear_eye_keeps_a_free_sightline_and_moves_one_behind_a_wall():
    rng = np.random.default_rng(5)
    xyz = _two_rooms(rng)
    occ = Occupancy(xyz)
    target = np.array([7.5, 2.0, 1.3])
    assert np.allclose(clear_eye(occ, np.array([7.0, 1.0, 1.5]), target, 0.2), [7.0, 1.0, 1.5])
    behind = np.array([4.5, 2.0, 1.5])
    assert not occ.clear(behind, target, 0.2)
    moved = clear_eye(occ, behind, target, 0.2, xyz.min(axis=0), xyz.max(axis=0))
    assert moved is not None
    assert moved[0] > 6.2, "the new eye stands in the target's room"
    assert occ.clear(moved, target, 0.2) and occ.free_around(moved)
    boxed = np.concatenate([xyz, _wall(rng, 7.0, 8.0, 1.5, 2.5, 30000)])
    inside = Occupancy(boxed)
    assert clear_eye(inside, behind, np.array([7.5, 2.0, 1.3]), 0.05) is None


def test_a_block_with_one_station_still_gets_the_ceiling_looks_of_max_stations():
    rng = np.random.default_rng(7)
    parts = [_wall(rng, 0.0, 5.5, -0.05, 0.0, 20000), _wall(rng, 0.0, 5.5, 4.0, 4.05, 20000),
             _wall(rng, -0.05, 0.0, 0.0, 4.0, 8000), _wall(rng, 5.5, 5.55, 0.0, 4.0, 8000),
             np.c_[rng.uniform(0, 5.5, 30000), rng.uniform(0, 4, 30000), np.zeros(30000)],
             np.c_[rng.uniform(0, 5.5, 30000), rng.uniform(0, 4, 30000), np.full(30000, 2.6)]]
    xyz = np.concatenate(parts)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    looks, info = initial_looks(xyz, lo, hi, 0.0, 2.6, Similarity.identity(), width=320, height=240, fov_deg=90.0,
                                around=4, up_looks=0, max_stations=2, ceiling=True, ceiling_per_station=4)
    stations = [i for i in info if "clearance_m" in i]
    ups = [i for i in info if i.get("mode") == "ceiling"]
    assert len(stations) == 1, "the room's far ends lack the clearance of a second station"
    assert 4 < len(ups) <= 8, f"the ceiling grid is capped at max_stations x 4 looks, got {len(ups)}"
