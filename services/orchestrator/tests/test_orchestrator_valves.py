"""What is reported as a detection: valves only on a pipe, labels only when confident enough."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.lifting import Evidence, InstanceMap
from asbuilt.orchestrator.results import off_pipe_valves

RNG = np.random.default_rng(2)


def _blob(centre, r=0.04, n=40):
    return np.asarray(centre, float) + RNG.normal(0, r / 2, (n, 3))


def test_a_valve_on_a_pipe_stays_and_a_lump_on_a_door_is_no_valve():
    t = np.linspace(0, 2, 200)[:, None]
    pipe = np.array([0.0, 1.0, 2.3]) + t * np.array([1.0, 0.0, 0.0]) + RNG.normal(0, 0.003, (200, 3))
    on_pipe = _blob([1.0, 1.0, 2.3])
    handle = _blob([3.5, 0.2, 1.0])
    pts = np.vstack([pipe, on_pipe, handle])
    imap = InstanceMap(len(pts))
    for k, (lo, hi, lab) in enumerate([(0, 200, "pipe"), (200, 240, "valve"), (240, 280, "valve")]):
        imap.add_observation(np.arange(lo, hi), Evidence(k, 0, 0.9, lab, 0.95, hi - lo))
    found = off_pipe_valves(imap, pts, 0.1)
    assert list(found) == [int(imap.owner[260])]
    assert "sits on a pipe" in found[int(imap.owner[260])]
    no_pipes = InstanceMap(len(pts))
    no_pipes.add_observation(np.arange(240, 280), Evidence(0, 0, 0.9, "valve", 0.95, 40))
    assert list(off_pipe_valves(no_pipes, pts, 0.1)) == [int(no_pipes.owner[260])]


def test_a_confident_label_on_a_poor_mask_is_reported_and_a_weak_one_is_not():
    from asbuilt.orchestrator.lifting import Instance
    from asbuilt.orchestrator.results import too_weak_to_report
    from asbuilt.orchestrator.settings import LoopSettings

    L = LoopSettings()
    sure_on_poor_mask = Instance(0, [Evidence(0, 0, 0.4, "light", 0.95, 100)])
    unsure_on_poor_mask = Instance(1, [Evidence(0, 0, 0.4, "light", 0.8, 100)])
    unsure_on_good_mask = Instance(2, [Evidence(0, 0, 0.9, "light", 0.8, 100)])
    guess = Instance(3, [Evidence(0, 0, 0.95, "light", 0.5, 100)])
    assert not too_weak_to_report(sure_on_poor_mask, L)
    assert too_weak_to_report(unsure_on_poor_mask, L)
    assert not too_weak_to_report(unsure_on_good_mask, L)
    assert too_weak_to_report(guess, L)



def test_a_sliver_smaller_than_any_device_is_not_named():
    from asbuilt.orchestrator.results import too_small_to_report
    from asbuilt.orchestrator.settings import LoopSettings

    L = LoopSettings()
    assert too_small_to_report(L.min_device_points - 1, L) and not too_small_to_report(L.min_device_points, L)
