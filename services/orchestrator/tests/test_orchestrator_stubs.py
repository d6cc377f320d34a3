"""The stub between a valve and the wall its main enters, read from free scan points on the main's axis; the
elbow by which a run laid along a wall turns into it."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.lifting import Evidence, InstanceMap
from asbuilt.orchestrator.stubs import stubs_beyond_devices, wall_entries

RNG = np.random.default_rng(4)


def _tube(x0, x1, n, r=0.03, y=0.2, z=2.4):
    """n scan points on the near half of a pipe along x (metres)."""
    x = np.linspace(x0, x1, n)
    a = RNG.uniform(-np.pi / 2, np.pi / 2, n)
    return np.c_[x, y - r * np.cos(a), z + r * np.sin(a)] + RNG.normal(0, 0.002, (n, 3))


def _site(stub_to: float):
    main = _tube(0.7, 3.0, 200)
    valve = RNG.normal([0.56, 0.2, 2.42], [0.025, 0.04, 0.04], (25, 3))
    stub = _tube(0.05, stub_to, 9)
    pts = np.vstack([main, valve, stub])
    imap = InstanceMap(len(pts))
    run, _ = imap.add_observation(np.arange(200), Evidence(0, 0, 0.9, "pipe", 0.95, 200))
    imap.add_observation(np.arange(200, 225), Evidence(0, 1, 0.9, "valve", 0.95, 25))
    return pts, imap, run


def test_free_points_between_a_valve_and_the_wall_its_main_enters_are_a_pipe_of_their_own():
    pts, imap, run = _site(0.45)
    planes = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    made = stubs_beyond_devices(imap, pts, planes)
    assert len(made) == 1 and made[0]["run"] == run and made[0]["points"] == 9
    new = made[0]["pipe"]
    assert set(imap.points_of(new)) == set(range(225, 234)) and imap.instances[new].label == "pipe"


def test_loose_points_beyond_a_valve_that_end_at_no_wall_stay_free():
    pts, imap, _ = _site(0.45)
    far_wall = np.array([[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]])
    assert stubs_beyond_devices(imap, pts, far_wall) == []
    assert (imap.owner[225:] < 0).all()


def test_a_stub_an_unnamed_mask_took_with_the_wall_corner_is_cut_out_of_it_but_a_named_object_keeps_its_points():
    pts, imap, run = _site(0.45)
    corner = np.c_[RNG.uniform(0.0, 0.01, 40), RNG.uniform(0.0, 0.4, 40), RNG.uniform(2.2, 2.6, 40)]
    pts = np.vstack([pts, corner])
    imap = InstanceMap(len(pts))
    run, _ = imap.add_observation(np.arange(200), Evidence(0, 0, 0.9, "pipe", 0.95, 200))
    imap.add_observation(np.arange(200, 225), Evidence(0, 1, 0.9, "valve", 0.95, 25))
    blob, _ = imap.add_observation(np.arange(225, len(pts)), Evidence(1, 0, 0.9, "unknown", 0.6, len(pts) - 225))
    planes = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    (made,) = stubs_beyond_devices(imap, pts, planes)
    assert set(imap.points_of(made["pipe"])) == set(range(225, 234)) and (imap.owner[234:] == blob).all()
    imap.owner[225:234] = blob
    imap.instances[blob].evidence[0].label = "light"
    assert stubs_beyond_devices(imap, pts, planes) == [], "a named instance is not an unnamed piece"


def _supply(rng, *, riser: bool = True, y: float = 0.056, elbow=((0.335, 0.02), (0.338, 0.036))):
    """A supply run laid level along the wall y = 0 (its room-side half scanned, radius 1.7 cm, axis y metres off
    the face) from x = 0.35 to 2.3, the riser it rises into at x = 2.3, the wall's face and the elbow's points
    (x, y) between the run's free end and the wall; (points, map, run id, elbow indices)."""
    n, r, z = 120, 0.017, 0.3
    x = rng.uniform(0.35, 2.3, n)
    a = rng.uniform(-np.pi / 2, np.pi / 2, n)
    run = np.c_[x, y + r * np.cos(a), z + r * np.sin(a)]
    up = np.c_[rng.normal(2.3, 0.004, 40), y + 0.017 + rng.normal(0, 0.002, 40), rng.uniform(0.33, 0.8, 40)]
    face = np.c_[rng.uniform(0, 2.6, 400), rng.normal(0, 0.002, 400), rng.uniform(0, 1.2, 400)]
    bend = np.array([[ex, ey, z + 0.004] for ex, ey in elbow]).reshape(-1, 3)
    pts = np.vstack([run, up, face, bend])
    imap = InstanceMap(len(pts))
    rid, _ = imap.add_observation(np.arange(n), Evidence(0, 0, 0.9, "pipe", 0.95, n))
    if riser:
        imap.add_observation(np.arange(n, n + 40), Evidence(0, 1, 0.9, "pipe", 0.95, 40))
    imap.add_observation(np.arange(n + 40, n + 440), Evidence(0, 2, 0.9, "wall", 0.95, 400))
    return pts, imap, rid, np.arange(n + 440, len(pts))


def test_the_points_between_a_runs_free_end_and_the_wall_it_turns_into_are_the_pipe_entering_it():
    rng = np.random.default_rng(21)
    wall = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    pts, imap, run, bend = _supply(rng)
    (entry,) = wall_entries(imap, pts, wall)
    assert entry["run"] == run and set(entry["points"].tolist()) == set(bend.tolist())
    pts, imap, run, bend = _supply(rng, elbow=((0.335, 0.003), (0.338, 0.036)))
    (entry,) = wall_entries(imap, pts, wall)
    assert entry["points"].tolist() == [bend[1]], "a point on the wall's face stays the wall's"


def test_no_entry_at_a_run_meeting_no_other_pipe_off_its_wall_or_with_a_lump_at_its_end():
    rng = np.random.default_rng(22)
    wall = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    for kw in ({"riser": False}, {"y": 0.3, "elbow": ((0.335, 0.1), (0.338, 0.2))},
               {"elbow": tuple((0.33 + 0.004 * k, 0.02 + 0.004 * k) for k in range(6))}):
        pts, imap, _, _ = _supply(rng, **kw)
        assert wall_entries(imap, pts, wall) == [], kw
