"""Drop columns below level runs: the drop and the head at its free end, read from sparse scan points."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.drops import drop_columns, end_risers, riser_columns
from asbuilt.orchestrator.lifting import Evidence, InstanceMap

CEILING = 2.8


def _run(rng, x0, x1, z, r=0.025, y=1.0, n=300):
    """Points on the lower half of a level pipe along x at height z (the side a scanner below sees)."""
    x = rng.uniform(x0, x1, n)
    a = rng.uniform(np.pi, 2 * np.pi, n)
    return np.stack([x, y + r * np.cos(a), z + r * np.sin(a)], 1)


def _column(rng, x, top, bottom, y=1.0, step=0.04, spread=0.008):
    """Points every `step` metres down a plumb line from top to bottom, a scan line's spacing."""
    z = np.arange(top, bottom, -step)
    return np.stack([x + rng.normal(0, spread, len(z)), y + rng.normal(0, spread, len(z)), z], 1)


def _scene(parts):
    pts = np.vstack([p for p, _ in parts])
    imap = InstanceMap(len(pts))
    start = 0
    for k, (p, lab) in enumerate(parts):
        if lab is not None:
            imap.add_observation(np.arange(start, start + len(p)), Evidence(k, 0, 0.9, lab, 0.95, len(p)))
        start += len(p)
    return pts, imap


def test_a_drop_below_a_branch_splits_into_the_drop_and_the_head_at_its_free_end():
    rng = np.random.default_rng(0)
    run = _run(rng, 0.0, 2.0, 2.6)
    drop = _column(rng, 1.0, 2.55, 2.42)
    head = _column(rng, 1.0, 2.395, 2.36, step=0.012, spread=0.012)
    pts, imap = _scene([(run, "pipe"), (drop, None), (head, None)])
    cols = drop_columns(imap, pts, CEILING)
    assert len(cols) == 1
    n_run, n_drop = len(run), len(drop)
    got_drop, got_head = set(cols[0]["drop"].tolist()), set(cols[0]["head"].tolist())
    assert got_head == set(range(n_run + n_drop, len(pts)))
    assert got_drop == set(range(n_run, n_run + n_drop))
    assert cols[0]["run"] == int(imap.owner[0])


def test_the_drop_a_mask_gave_to_its_run_is_found_but_not_a_riser_to_the_floor_or_a_drop_from_a_run_low_in_the_room():
    rng = np.random.default_rng(1)
    run = _run(rng, 0.0, 2.0, 2.6)
    drop = _column(rng, 0.5, 2.55, 2.40)
    riser = _column(rng, 1.5, 2.55, 0.1)
    low_run = _run(rng, 0.0, 2.0, 1.0, y=3.0)
    low_drop = _column(rng, 1.0, 0.95, 0.82, y=3.0)
    pts, imap = _scene([(np.vstack([run, drop]), "pipe"), (riser, None), (low_run, "pipe"), (low_drop, None)])
    cols = drop_columns(imap, pts, CEILING)
    assert len(cols) == 1
    assert set(cols[0]["points"].tolist()) == set(range(len(run), len(run) + len(drop)))


def test_a_column_two_runs_meet_over_goes_to_one_and_a_wide_lump_below_is_no_column():
    rng = np.random.default_rng(2)
    left, right = _run(rng, 0.0, 1.0, 2.6), _run(rng, 1.0, 2.0, 2.6)
    drop = _column(rng, 1.0, 2.55, 2.40)
    lump = np.array([0.4, 1.0, 2.45]) + rng.uniform(-0.1, 0.1, (40, 3))
    pts, imap = _scene([(left, "pipe"), (right, "pipe"), (drop, None), (lump, None)])
    cols = drop_columns(imap, pts, CEILING)
    assert len(cols) == 1
    assert len(cols[0]["points"]) == len(drop)


def test_a_large_instance_below_a_run_keeps_its_points():
    rng = np.random.default_rng(3)
    run = _run(rng, 0.0, 2.0, 2.6)
    light = _column(rng, 1.0, 2.55, 2.40, step=0.005)
    pts, imap = _scene([(run, "pipe"), (light, "light")])
    assert drop_columns(imap, pts, CEILING) == []


def _run_y(rng, y0, y1, z, x=1.0, r=0.02, n=300):
    """Points on the lower half of a level pipe along y at height z."""
    y = rng.uniform(y0, y1, n)
    a = rng.uniform(np.pi, 2 * np.pi, n)
    return np.stack([x + r * np.cos(a), y, z + r * np.sin(a)], 1)


def test_a_riser_from_the_main_up_to_its_branch_is_cut_out_of_the_runs_that_hold_it():
    rng = np.random.default_rng(4)
    main = _run(rng, 0.0, 2.0, 2.3, r=0.04)
    branch = _run_y(rng, 1.0, 3.0, 2.6)
    riser = _column(rng, 1.0, 2.56, 2.36)
    pts, imap = _scene([(np.vstack([main, riser[:2]]), "pipe"), (branch, "pipe"), (riser[2:], None)])
    cols = riser_columns(imap, pts)
    assert len(cols) == 1
    assert set(cols[0]["points"].tolist()) == set(range(len(main), len(main) + 2)) | set(
        range(len(main) + 2 + len(branch), len(pts)))
    assert (cols[0]["lower"], cols[0]["upper"]) == (int(imap.owner[0]), int(imap.owner[len(main) + 2]))


def test_no_riser_between_runs_that_cross_without_one_or_do_not_meet_seen_from_above():
    rng = np.random.default_rng(5)
    main = _run(rng, 0.0, 2.0, 2.3, r=0.04)
    crossing = _run_y(rng, -1.0, 1.0, 2.6, x=1.0)
    apart = _run_y(rng, 1.0, 3.0, 2.6, x=3.0)
    pts, imap = _scene([(main, "pipe"), (crossing, "pipe"), (apart, "pipe")])
    assert riser_columns(imap, pts) == []


def test_a_head_seen_apart_from_its_drop_is_the_drop_s_head_but_a_sparse_riser_below_is_no_head():
    rng = np.random.default_rng(5)
    run = _run(rng, 0.0, 2.0, 2.6)
    drop = _column(rng, 1.0, 2.55, 2.43)
    head = np.array([[1.005, 1.0, 2.33], [0.995, 1.005, 2.32]])
    pts, imap = _scene([(run, "pipe"), (drop, None), (head, None)])
    (col,) = drop_columns(imap, pts, CEILING)
    assert set(col["head"].tolist()) == {len(pts) - 2, len(pts) - 1}
    assert set(col["drop"].tolist()) == set(range(len(run), len(run) + len(drop)))
    riser = _column(rng, 1.0, 2.31, 1.2, step=0.08)
    pts, imap = _scene([(run, "pipe"), (drop, None), (riser, None)])
    assert drop_columns(imap, pts, CEILING) == [], "points on down to the floor: a riser, not a drop"


def test_a_drop_seen_in_two_stretches_a_scan_line_apart_is_one_column():
    rng = np.random.default_rng(6)
    run = _run(rng, 0.0, 2.0, 2.6)
    upper = _column(rng, 1.0, 2.55, 2.52, step=0.015, spread=0.004)
    lower = _column(rng, 1.0, 2.46, 2.40, step=0.015, spread=0.004)
    pts, imap = _scene([(np.vstack([run, upper, lower]), "pipe")])
    (col,) = drop_columns(imap, pts, CEILING)
    assert set(col["points"].tolist()) == set(range(len(run), len(pts)))
    assert col["axis"][2] + 0.15 < col["t"] < col["axis"][3] - 0.15, "it leaves the run mid-way: a tee"


def test_a_drop_ending_on_a_named_head_is_all_drop_and_a_riser_ending_on_a_run_below_has_no_head():
    rng = np.random.default_rng(7)
    run = _run(rng, 0.0, 2.0, 2.6)
    drop = _column(rng, 1.0, 2.55, 2.42)
    head = _column(rng, 1.0, 2.40, 2.34, step=0.001, spread=0.012)
    pts, imap = _scene([(run, "pipe"), (drop, None), (head, "sprinkler")])
    (col,) = drop_columns(imap, pts, CEILING)
    assert set(col["drop"].tolist()) == set(range(len(run), len(run) + len(drop))) and len(col["head"]) == 0
    assert col["named"]
    branch = _run_y(rng, 1.0, 3.0, 2.6)
    riser = _column(rng, 1.0, 2.56, 2.32)
    main_a, main_b = _run(rng, 0.0, 0.97, 2.3, r=0.04), _run(rng, 1.03, 2.0, 2.3, r=0.04)
    piece = _run(rng, 0.975, 1.025, 2.3, r=0.04, n=6)
    pts, imap = _scene([(branch, "pipe"), (riser, None), (main_a, "pipe"), (piece, "pipe"), (main_b, "pipe")])
    (col,) = drop_columns(imap, pts, CEILING)
    n = len(branch) + len(riser)
    got, on_main = set(col["points"].tolist()), set(range(n + len(main_a), n + len(main_a) + 6))
    assert set(range(len(branch), n)) <= got and len(got & on_main) >= 3 and got <= set(range(len(branch), n)) | on_main
    assert len(col["head"]) == 0, "a riser from the main below (a piece of it at its foot), no head"


def test_the_two_sides_of_a_drop_that_two_runs_meeting_over_it_hold_are_one_column():
    rng = np.random.default_rng(8)
    left, right = _run(rng, 0.0, 1.0, 2.6), _run(rng, 1.0, 2.0, 2.6)
    drop = _column(rng, 1.0, 2.55, 2.40, step=0.02, spread=0.0)
    half = np.arange(len(drop)) % 2 == 0
    drop[:, 0] += np.where(half, -0.01, 0.01)
    pts, imap = _scene([(np.vstack([left, drop[half]]), "pipe"), (np.vstack([right, drop[~half]]), "pipe")])
    (col,) = drop_columns(imap, pts, CEILING)
    n = len(left) + half.sum()
    assert set(col["points"].tolist()) == set(range(len(left), n)) | set(range(n + len(right), len(pts)))


def test_a_drop_one_mask_took_as_an_unknown_piece_gives_its_points_up_but_a_large_piece_keeps_them():
    rng = np.random.default_rng(9)
    run = _run(rng, 0.0, 2.0, 2.6)
    drop = _column(rng, 1.0, 2.55, 2.42, step=0.005, spread=0.004)
    scrap = rng.uniform([1.2, 1.1, 2.5], [1.4, 1.2, 2.55], (10, 3))
    pts, imap = _scene([(run, "pipe"), (np.vstack([drop, scrap]), "unknown")])
    (col,) = drop_columns(imap, pts, CEILING)
    assert set(col["points"].tolist()) == set(range(len(run), len(run) + len(drop)))
    lump = rng.uniform([1.2, 1.1, 2.5], [1.4, 1.2, 2.55], (40, 3))
    pts, imap = _scene([(run, "pipe"), (np.vstack([drop, lump]), "unknown")])
    assert drop_columns(imap, pts, CEILING) == []


def test_a_drop_where_two_runs_meet_is_one_column_though_each_run_looks_only_past_its_own_end():
    rng = np.random.default_rng(10)
    left, right = _run(rng, 0.0, 0.97, 2.6), _run(rng, 1.02, 2.0, 2.6)
    line = _column(rng, 1.0, 2.55, 2.40, step=0.02, spread=0.0)
    drop = np.vstack([line - [0.015, 0, 0], line + [0.015, 0, 0]])
    pts, imap = _scene([(left, "pipe"), (right, "pipe"), (drop, None)])
    (col,) = drop_columns(imap, pts, CEILING)
    assert set(col["points"].tolist()) == set(range(len(left) + len(right), len(pts)))


def _riser(rng, x, bottom, top, y=1.0, r=0.03, step=0.07):
    """Two scan lines (a riser's near side seen from below, r apart either way) every `step` metres up a plumb line."""
    z = np.arange(bottom, top, step)
    return np.vstack([np.stack([np.full_like(z, x + dx), np.full_like(z, y - 0.02), z], 1) for dx in (-r, r)])


def test_a_riser_standing_on_a_runs_end_up_to_the_ceiling_is_cut_off_as_one_column():
    rng = np.random.default_rng(11)
    run = _run(rng, 0.0, 2.0, 2.3, r=0.04)
    riser = _riser(rng, 2.04, 2.36, CEILING - 0.05)
    above_mid = _riser(rng, 1.0, 2.36, CEILING - 0.05)
    pts, imap = _scene([(run, "pipe"), (riser, None), (above_mid, None)])
    (col,) = end_risers(imap, pts, CEILING)
    assert set(col["points"].tolist()) == set(range(len(run), len(run) + len(riser)))
    assert col["run"] == int(imap.owner[0])


def test_no_end_riser_where_a_vertical_pipe_passes_the_runs_end_or_a_wide_lump_sits_on_it():
    rng = np.random.default_rng(12)
    run = _run(rng, 0.0, 2.0, 2.3, r=0.04)
    upper = _riser(rng, 2.04, 2.36, CEILING - 0.05)
    lower = _riser(rng, 2.04, 0.3, 2.2)
    pts, imap = _scene([(run, "pipe"), (upper, None), (lower, "pipe")])
    assert end_risers(imap, pts, CEILING) == []
    lump = np.array([0.0, 1.0, 2.5]) + rng.uniform(-0.08, 0.08, (40, 3))
    pts, imap = _scene([(run, "pipe"), (lump, None)])
    assert end_risers(imap, pts, CEILING) == []


def test_a_drop_a_little_past_the_seen_end_of_its_branch_is_found_but_not_one_farther_on():
    rng = np.random.default_rng(13)
    run = _run(rng, 0.0, 2.0, 2.6)
    near = _column(rng, 2.08, 2.55, 2.40)
    far = _column(rng, 2.25, 2.55, 2.40)
    pts, imap = _scene([(run, "pipe"), (near, None), (far, None)])
    (col,) = drop_columns(imap, pts, CEILING)
    assert set(col["points"].tolist()) == set(range(len(run), len(run) + len(near)))


def test_three_points_over_five_centimetres_are_all_drop_but_the_lowest_of_a_sparse_drop_is_its_thin_head():
    rng = np.random.default_rng(14)
    run = _run(rng, 0.0, 2.0, 2.6)
    short = _column(rng, 1.0, 2.55, 2.49, step=0.025, spread=0.003)
    pts, imap = _scene([(run, "pipe"), (short, None)])
    (col,) = drop_columns(imap, pts, CEILING)
    assert len(short) == 3 and len(col["head"]) == 0
    assert set(col["drop"].tolist()) == set(range(len(run), len(pts)))
    for step, top in ((0.04, 2.55), (0.065, 2.56)):
        thin = _column(rng, 1.0, top, 2.42, step=step, spread=0.003)
        pts, imap = _scene([(run, "pipe"), (thin, None)])
        (col,) = drop_columns(imap, pts, CEILING)
        assert col["head"].tolist() == [len(pts) - 1], f"drop points {step * 100:.1f} cm apart above one head point"


def test_a_riser_seen_edge_on_with_scan_lines_six_centimetres_apart_is_one_column():
    rng = np.random.default_rng(15)
    main = _run(rng, 0.0, 2.0, 2.3, r=0.04)
    branch = _run_y(rng, 1.0, 3.0, 2.6)
    riser = _column(rng, 1.0, 2.53, 2.36, step=0.057, spread=0.003)
    pts, imap = _scene([(main, "pipe"), (branch, "pipe"), (riser, None)])
    (col,) = riser_columns(imap, pts)
    assert set(col["points"].tolist()) == set(range(len(main) + len(branch), len(pts)))
    sides = np.vstack([riser[::2] - [0.022, 0, 0], riser[1::2] + [0.022, 0, 0]])
    pts, imap = _scene([(main, "pipe"), (branch, "pipe"), (sides, None)])
    (col,) = riser_columns(imap, pts)
    assert len(col["points"]) == len(sides), "its two sides, one scan line each, staggered"


def test_a_valve_body_under_a_main_is_no_column_and_a_short_column_is_a_drop_without_a_head():
    rng = np.random.default_rng(16)
    main = _run(rng, 0.0, 2.0, 2.6, r=0.05)
    body = _column(rng, 1.0, 2.54, 2.525, step=0.012, spread=0.01)
    pts, imap = _scene([(main, "pipe"), (body, None)])
    assert drop_columns(imap, pts, CEILING) == [], "a valve's body 2.5 cm under the main's bottom"
    run = _run(rng, 0.0, 2.0, 2.6)
    short = _column(rng, 1.0, 2.56, 2.50, step=0.03, spread=0.003)
    pts, imap = _scene([(run, "pipe"), (short, None)])
    (col,) = drop_columns(imap, pts, CEILING)
    assert len(col["head"]) == 0 and len(col["drop"]) == len(short), "its foot 7.5 cm under the run: no head yet"
