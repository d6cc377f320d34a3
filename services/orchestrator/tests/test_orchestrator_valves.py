"""What is reported as a detection: valves only on a pipe, labels only when confident enough."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_a_device_floor_below_three_points_is_refused_at_the_edge():
    from asbuilt.core.errors import InputError
    from asbuilt.orchestrator.settings import parse_inputs

    assert parse_inputs({"scan": "c.ply", "min_device_points": 3}).loop.min_device_points == 3
    with pytest.raises(InputError, match="min_device_points"):
        parse_inputs({"scan": "c.ply", "min_device_points": 2})


def _seen_tube(x0, x1, radius, n, rng, *, y=1.0, z=2.3):
    """(n, 3) points of the half of a tube along x (radius metres) that a scanner below sees, 2 mm noise."""
    x = rng.uniform(x0, x1, n)
    a = rng.uniform(-0.55 * np.pi, 0.55 * np.pi, n)
    return np.column_stack([x, y + radius * np.sin(a), z - radius * np.cos(a)]) + rng.normal(0, 0.002, (n, 3))


def _labelled(n, spans):
    """An instance map of n points holding one instance per (lo, hi, label) span of point indices."""
    imap = InstanceMap(n)
    for k, (lo, hi, lab) in enumerate(spans):
        imap.add_observation(np.arange(lo, hi), Evidence(k, 0, 0.9, lab, 0.95, hi - lo))
    return imap


def test_a_collar_or_a_tee_named_valve_goes_back_to_its_pipe_and_a_valve_body_stays():
    from asbuilt.orchestrator.pipes import fittings_not_devices

    for seed in range(6):
        rng = np.random.default_rng(seed)
        r = rng.uniform(0.016, 0.05)
        pipe = _seen_tube(0.0, 2.0, r, 300, rng)
        collar = _seen_tube(0.5, 0.56, 1.2 * r, 25, rng)
        body = _seen_tube(1.45, 1.55, 1.85 * r, 40, rng)
        pts = np.vstack([pipe, collar, body])
        imap = _labelled(len(pts), [(0, 300, "pipe"), (300, 325, "valve"), (325, 365, "valve")])
        pipe_id, collar_id, valve_id = (int(imap.owner[i]) for i in (0, 300, 325))
        assert fittings_not_devices(imap, pts) == [(pipe_id, collar_id)], seed
        assert (imap.owner[300:325] == pipe_id).all() and imap.instances[pipe_id].label == "pipe"
        assert imap.instances[valve_id].label == "valve" and (imap.owner[325:] == valve_id).all()
        z = np.arange(2.3 - r - 0.03, 2.3 - 0.28, -0.03)
        drop = np.column_stack([np.full_like(z, 0.53), np.full_like(z, 1.0), z]) + rng.normal(0, 0.003, (len(z), 3))
        pts = np.vstack([pipe, collar, drop, body])
        n_tee = 25 + len(drop)
        imap = _labelled(len(pts), [(0, 300, "pipe"), (300, 300 + n_tee, "valve"), (300 + n_tee, len(pts), "valve")])
        pipe_id, tee_id, valve_id = (int(imap.owner[i]) for i in (0, 300, len(pts) - 1))
        tees = []
        assert fittings_not_devices(imap, pts, tees=tees) == [(pipe_id, tee_id)], seed
        (tee,) = tees
        assert np.linalg.norm(np.asarray(tee) - [0.53, 1.0, 2.3]) < 0.03, "the run stays cut where the drop leaves it"
        held = np.arange(300, 300 + n_tee)
        low = held[pts[held, 2] < 2.3 - 2.2 * r - 0.03]
        assert (imap.owner[300:325] == pipe_id).all() and len(low) >= 3 and (imap.owner[low] == -1).all()
        assert imap.instances[valve_id].label == "valve", "a valve body a little under its run stays"


def test_a_stretch_of_a_run_named_sprinkler_goes_back_to_it_and_a_head_below_its_drop_stays():
    from asbuilt.orchestrator.pipes import fittings_not_devices

    for seed in range(6):
        rng = np.random.default_rng(seed)
        r = rng.uniform(0.016, 0.03)
        run = _seen_tube(0.0, 2.0, r, 300, rng)
        stretch = _seen_tube(0.8, 0.86, r, 15, rng)
        drop = _seen_tube(0.0, 0.18, 0.018, 60, rng)[:, [1, 2, 0]] * [1, 1, -1] + [0.5, -0.3, 2.1]
        head = np.array([1.5, 2.0, 1.88]) + rng.normal(0, 0.01, (20, 3))
        pts = np.vstack([run, stretch, drop, head])
        imap = InstanceMap(len(pts))
        spans = [(0, 300, "pipe"), (300, 315, "sprinkler"), (315, 375, "pipe"), (375, 395, "sprinkler")]
        for k, (lo, hi, lab) in enumerate(spans):
            imap.add_observation(np.arange(lo, hi), Evidence(k, 0, 0.9, lab, 0.95, hi - lo))
        run_id, stretch_id, head_id = (int(imap.owner[i]) for i in (0, 300, 375))
        assert fittings_not_devices(imap, pts) == [(run_id, stretch_id)], seed
        assert imap.instances[head_id].label == "sprinkler" and (imap.owner[375:] == head_id).all()
        level = pts.copy()
        level[375:, 2] += 0.12
        imap = _labelled(len(pts), spans)
        assert (int(imap.owner[315]), head_id) in fittings_not_devices(imap, level), "a 'head' level with its pipe"


def test_a_patch_of_a_runs_underside_named_sprinkler_goes_back_though_the_run_is_seen_as_a_shallow_arc():
    from asbuilt.orchestrator.pipes import fittings_not_devices

    for seed in range(6):
        rng = np.random.default_rng(seed)
        r = 0.045
        x, a = rng.uniform(0.0, 2.0, 300), rng.uniform(-0.12 * np.pi, 0.12 * np.pi, 300)
        run = np.column_stack([x, 1.0 + r * np.sin(a), 2.5 - r * np.cos(a)])
        xs, b = rng.uniform(0.9, 0.95, 10), rng.uniform(0.15 * np.pi, 0.3 * np.pi, 10)
        patch = np.column_stack([xs, 1.0 + r * np.sin(b), 2.5 - r * np.cos(b)])
        pts = np.vstack([run, patch]) + rng.normal(0, 0.002, (310, 3))
        imap = InstanceMap(len(pts))
        imap.add_observation(np.arange(300), Evidence(0, 0, 0.9, "pipe", 0.95, 300))
        imap.add_observation(np.arange(300, 310), Evidence(1, 0, 0.9, "sprinkler", 0.95, 10))
        run_id, patch_id = int(imap.owner[0]), int(imap.owner[300])
        assert fittings_not_devices(imap, pts) == [(run_id, patch_id)], seed
        assert (imap.owner[300:] == run_id).all()


def _plumb_bar(x, y, z0, z1, step=0.03):
    """Scan points every `step` metres up a plumb line at (x, y), z0 to z1 metres."""
    z = np.arange(z0, z1, step)
    return np.column_stack([np.full_like(z, x), np.full_like(z, y), z])


def test_plumb_pipes_ending_in_the_air_and_joined_to_nothing_are_not_pipes_but_risers_and_supplies_are():
    from asbuilt.orchestrator.results import floating_pipes

    screen = [_plumb_bar(1.0, 1.0 + 0.08 * k, 0.45, 1.3) for k in range(4)]
    riser = _plumb_bar(3.0, 0.1, 0.3, 2.75)
    supply = _plumb_bar(4.0, 0.1, 0.6, 1.4)
    basin = np.array([4.0, 0.12, 0.58]) + RNG.normal(0, 0.01, (30, 3))
    parts = screen + [riser, supply, basin]
    pts = np.vstack(parts)
    imap = InstanceMap(len(pts))
    start, ids = 0, []
    for k, part in enumerate(parts):
        label = "basin" if part is basin else "pipe"
        got, _ = imap.add_observation(np.arange(start, start + len(part)), Evidence(k, 0, 0.9, label, 0.95, len(part)))
        ids.append(got)
        start += len(part)
    found = floating_pipes(imap, pts, 0.0, 2.8)
    assert sorted(found) == sorted(ids[:4]), "the screen's lines touch only each other; the riser reaches the ceiling"
    assert "connects" in found[ids[0]]
