"""Synthetic site generator: determinism, variation, category coverage, ground-truth consistency, pipe topology
and the splat -> cloud transform."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from asbuilt.core.errors import InputError
from asbuilt.synth import CATEGORIES, decode_ids, generate_site
from asbuilt.synth.layout import build_layout

NOISE_M = 0.005


@pytest.fixture(scope="module")
def site():
    return generate_site(11)


@pytest.fixture(scope="module")
def other():
    return generate_site(12)


def _to_cloud(site, x: np.ndarray) -> np.ndarray:
    m = site.splat_to_cloud
    return np.asarray(x, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


def _instances(site) -> dict[int, dict]:
    return {i["id"]: i for i in site.gt["instances"]}


def test_same_seed_gives_identical_site(site):
    again = generate_site(11)
    np.testing.assert_array_equal(again.splat.means, site.splat.means)
    np.testing.assert_array_equal(again.splat.sh, site.splat.sh)
    np.testing.assert_array_equal(again.cloud_xyz, site.cloud_xyz)
    np.testing.assert_array_equal(again.cloud_rgb, site.cloud_rgb)
    assert again.gt == site.gt
    assert again.anchors == site.anchors


def test_seeds_vary_layout_colours_and_frame(site, other):
    a, b = site.gt, other.gt
    assert a["rooms"] != b["rooms"]
    assert a["splat_to_cloud"]["scale"] != b["splat_to_cloud"]["scale"]
    assert len(site.cloud_xyz) != len(other.cloud_xyz) or not np.array_equal(site.cloud_xyz, other.cloud_xyz)
    layouts = [build_layout(np.random.default_rng(seed), "small").scene for seed in range(8)]
    signatures = {tuple(sorted((i.category for i in sb.instances))) for sb in layouts}
    assert len(signatures) > 2, "instance counts should vary across seeds"
    partition_colours = {sb.materials[sb.m("partition")].rgb for sb in layouts}
    assert len(partition_colours) > 3, "palettes should vary across seeds"


def test_every_category_in_every_size_across_seeds():
    for size, seeds in (("small", range(15)), ("medium", range(4))):
        for seed in seeds:
            cats = {i.category for i in build_layout(np.random.default_rng(seed), size).scene.instances}
            assert cats == set(CATEGORIES), f"{size} seed {seed} misses {set(CATEGORIES) - cats}"


def test_every_category_has_points_and_gaussians(site):
    for cat in CATEGORIES:
        of_cat = [i for i in site.gt["instances"] if i["category"] == cat]
        assert sum(i["points"] for i in of_cat) > 0, cat
        assert all(i["gaussians"] > 0 for i in of_cat), cat


def test_default_size_budget(site, other):
    for s in (site, other):
        assert 80_000 <= len(s.splat) <= 230_000
        assert 100_000 <= len(s.cloud_xyz) <= 300_000


def test_per_point_ids_match_instance_list(site):
    inst = _instances(site)
    ids = site.cloud_instance
    assert ids.shape == (len(site.cloud_xyz),)
    assert ids.min() >= -1 and ids.max() < len(inst)
    counts = np.bincount(ids[ids >= 0], minlength=len(inst))
    assert [inst[k]["points"] for k in range(len(inst))] == counts.tolist()
    g = site.splat_instance
    assert g.shape == (len(site.splat),)
    counts = np.bincount(g[g >= 0], minlength=len(inst))
    assert [inst[k]["gaussians"] for k in range(len(inst))] == counts.tolist()
    np.testing.assert_array_equal(decode_ids(site.gt["cloud_instance"]), ids)
    np.testing.assert_array_equal(decode_ids(site.gt["splat_instance"]), g)
    assert 0 < (ids == -1).mean() < 0.01


def test_aabbs_contain_their_points(site):
    for k, entry in _instances(site).items():
        pts = site.cloud_xyz[site.cloud_instance == k]
        if len(pts) == 0:
            continue
        lo, hi = np.array(entry["aabb"]["min"]), np.array(entry["aabb"]["max"])
        margin = 3 * NOISE_M + 1e-3
        assert (pts >= lo - margin).all() and (pts <= hi + margin).all(), (k, entry["category"])


def test_transform_maps_gaussians_onto_their_instance_points(site):
    inst = _instances(site)
    means = _to_cloud(site, site.splat.means)
    checked = 0
    for k, entry in inst.items():
        pts = site.cloud_xyz[site.cloud_instance == k]
        if len(pts) < 200:
            continue
        g = means[site.splat_instance == k]
        lo, hi = np.array(entry["aabb"]["min"]), np.array(entry["aabb"]["max"])
        assert (g >= lo - 1e-3).all() and (g <= hi + 1e-3).all(), entry["category"]
        d, _ = cKDTree(g).query(pts)
        assert np.median(d) < 0.03, (entry["category"], float(np.median(d)))
        checked += 1
    assert checked >= 10


def test_anchor_pairs_follow_the_transform_and_are_spread(site):
    pairs = site.anchors["pairs"]
    assert len(pairs) >= 4
    splat_pts = np.array([p["splat"] for p in pairs])
    cloud_pts = np.array([p["cloud"] for p in pairs])
    assert np.abs(_to_cloud(site, splat_pts) - cloud_pts).max() < 0.03
    sv = np.linalg.svd(cloud_pts - cloud_pts.mean(0), compute_uv=False)
    assert sv[-1] > 0.5, "anchor pairs must not be coplanar"
    m = site.splat_to_cloud
    scale = site.gt["splat_to_cloud"]["scale"]
    rot = np.array(site.gt["splat_to_cloud"]["rotation"])
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(m[:3, :3], scale * rot, atol=1e-9)
    np.testing.assert_allclose(np.array(site.gt["splat_to_cloud"]["matrix"]), m)


def test_topology_references_and_geometry(site):
    inst = _instances(site)
    allowed = {
        "connects": ({"pipe"}, {"pipe"}),
        "ends_with": ({"pipe"}, {"valve", "sprinkler"}),
        "terminates_at": ({"pipe"}, {"wall", "ceiling", "floor"}),
        "attached_to": ({"pipe"}, {"wall", "ceiling"}),
    }
    ends: dict[int, int] = {}
    for e in site.gt["topology"]:
        a, b = inst[e["a"]], inst[e["b"]]
        src, dst = allowed[e["relation"]]
        assert a["category"] in src and b["category"] in dst, e
        p = np.array(e["point"])
        if e["relation"] == "attached_to":
            continue
        axis = np.array(a["attributes"]["axis"])
        r = a["attributes"]["radius"]
        near_end = np.linalg.norm(axis - p, axis=1).min()
        assert near_end < 3 * r + 0.01, (e, near_end)
        tol = r + b.get("attributes", {}).get("radius", 0.0) + 0.01
        for box in (a["aabb"], b["aabb"]):
            assert (p >= np.array(box["min"]) - tol).all() and (p <= np.array(box["max"]) + tol).all(), e
        ends[e["a"]] = ends.get(e["a"], 0) + 1
        if e["relation"] == "connects":
            ends[e["b"]] = ends.get(e["b"], 0) + 1
    pipes = [k for k, v in inst.items() if v["category"] == "pipe"]
    for k in pipes:
        assert ends.get(k, 0) >= 2, f"pipe {k} has a dangling end"
    referenced = {e["b"] for e in site.gt["topology"] if e["relation"] == "ends_with"}
    for k, v in inst.items():
        if v["category"] in ("valve", "sprinkler"):
            assert k in referenced, f"{v['category']} {k} is on no pipe end"
    rels = {e["relation"] for e in site.gt["topology"]}
    assert rels == set(allowed)


def test_sprinklers_hang_at_drop_ends_below_the_ceiling(site):
    inst = _instances(site)
    rooms = {r["id"]: r for r in site.gt["rooms"]}
    for e in site.gt["topology"]:
        if e["relation"] == "ends_with" and inst[e["b"]]["category"] == "sprinkler":
            spr = inst[e["b"]]
            ceiling_z = rooms[spr["room"]]["max"][2]
            assert 0.1 < ceiling_z - spr["aabb"]["max"][2] < 0.6
            size = np.array(spr["aabb"]["max"]) - np.array(spr["aabb"]["min"])
            assert size.max() < 0.1


def test_gaussians_are_flat_discs_on_their_surfaces(site):
    g = site.splat_instance >= 0
    s = site.splat.scales[g]
    assert np.allclose(np.linalg.norm(site.splat.quats, axis=1), 1.0, atol=1e-5)
    assert np.median(s.min(1) / s.max(1)) < 0.2
    floor = next(i["id"] for i in site.gt["instances"] if i["category"] == "floor")
    q = site.splat.quats[site.splat_instance == floor].astype(np.float64)
    w, x, y, z = q.T
    third_col = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1)
    normal_cloud = third_col @ site.splat_to_cloud[:3, :3].T
    normal_cloud /= np.linalg.norm(normal_cloud, axis=1, keepdims=True)
    assert np.abs(normal_cloud[:, 2]).min() > 0.999


def test_cloud_has_range_noise_and_scan_shadows(site):
    floor = next(i for i in site.gt["instances"] if i["category"] == "floor")
    z = site.cloud_xyz[site.cloud_instance == floor["id"], 2]
    assert np.abs(z).max() <= 3 * NOISE_M + 1e-9
    assert 0.0005 < z.std() < NOISE_M
    means = _to_cloud(site, site.splat.means)
    keep = site.splat_instance >= 0
    d_g, _ = cKDTree(site.cloud_xyz).query(means[keep], distance_upper_bound=0.1)
    assert (d_g > 0.1).mean() > 0.02, "some surfaces must be hidden from every scanner"
    good = site.cloud_instance >= 0
    tree = cKDTree(means[keep])
    d_p, j = tree.query(site.cloud_xyz[good])
    assert np.median(d_p) < 0.02


def test_bad_arguments_are_rejected():
    with pytest.raises(InputError, match="size"):
        generate_site(1, "huge")
    with pytest.raises(InputError, match="seed"):
        generate_site(-3)
