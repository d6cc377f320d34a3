"""The stub between a valve and the wall its main enters, read from free scan points on the main's axis."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.lifting import Evidence, InstanceMap
from asbuilt.orchestrator.stubs import stubs_beyond_devices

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
