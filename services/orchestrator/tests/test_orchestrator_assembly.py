"""Window assembly on constructed scan points: frame pieces in the window's plane and outline join the window,
a pipe crossing in front of it and a door beside it do not."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.assembly import assemble_windows
from asbuilt.orchestrator.lifting import Evidence, InstanceMap

RNG = np.random.default_rng(4)


def _bar(a, b, n=60, noise=0.004):
    t = np.linspace(0, 1, n)[:, None]
    return np.asarray(a, float) + t * (np.asarray(b, float) - np.asarray(a, float)) + RNG.normal(0, noise, (n, 3))


def test_frame_pieces_join_their_window_and_a_crossing_pipe_and_a_door_stay():
    window = np.vstack([_bar([1.0, 0.0, 1.0], [2.0, 0.0, 1.0]), _bar([1.0, 0.0, 2.0], [2.0, 0.0, 2.0])])
    mullion = _bar([1.5, 0.01, 1.05], [1.5, 0.01, 1.95])
    jamb = _bar([1.02, -0.01, 1.05], [1.02, -0.01, 1.95])
    pipe = _bar([0.0, 0.05, 1.5], [3.0, 0.05, 1.5], n=150)
    door = np.vstack([_bar([2.3, 0.0, 0.0], [2.3, 0.0, 2.0]), _bar([3.1, 0.0, 0.0], [3.1, 0.0, 2.0])])
    parts = [(window, "window"), (mullion, "pipe"), (jamb, "unknown"), (pipe, "pipe"), (door, "door")]
    pts = np.vstack([p for p, _ in parts])
    imap = InstanceMap(len(pts))
    start, ids = 0, []
    for k, (p, lab) in enumerate(parts):
        idx = np.arange(start, start + len(p))
        ids.append(imap.add_observation(idx, Evidence(k, 0, 0.9, lab, 0.95, len(p)))[0])
        start += len(p)
    joined = assemble_windows(imap, pts)
    assert sorted(o for _, o in joined) == sorted([ids[1], ids[2]])
    assert imap.instances[ids[0]].label == "window"
    assert len(imap.points_of(ids[0])) == len(window) + len(mullion) + len(jamb)
    assert ids[3] in imap.instances and ids[4] in imap.instances
