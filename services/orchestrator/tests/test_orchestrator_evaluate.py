"""Evaluation: IoU matching one-to-one per category, TP/FP/FN, topology found through matches."""

from __future__ import annotations

import json

import numpy as np

from asbuilt.orchestrator.evaluate import evaluate, format_table, load_gt, match


def _gt_pred():
    gt = np.full(100, -1)
    gt[0:20] = 0   # door
    gt[20:40] = 1  # light
    gt[40:60] = 2  # light
    gt[60:80] = 3  # pipe
    gt[80:90] = 4  # valve
    pred = np.full(100, -1)
    pred[0:18] = 10          # door, IoU 0.9
    pred[20:31] = 11         # light covering 11 of 20 → IoU 0.55
    pred[31:40] = 12         # second light piece on the same gt: no match (IoU 0.45)
    pred[40:60] = 13         # a "vent" on a light: wrong category
    pred[60:80] = 14         # pipe exact
    gcat = {0: "door", 1: "light", 2: "light", 3: "pipe", 4: "valve"}
    pcat = {10: "door", 11: "light", 12: "light", 13: "vent", 14: "pipe"}
    return gt, pred, gcat, pcat


def test_matching_is_one_to_one_same_category_and_iou_thresholded():
    gt, pred, gcat, pcat = _gt_pred()
    m, ious = match(gt, pred, gcat, pcat)
    assert m == {0: 10, 1: 11, 3: 14}
    assert abs(ious[(1, 12)] - 9 / 20) < 1e-9


def test_counts_and_topology():
    gt, pred, gcat, pcat = _gt_pred()
    rep = evaluate({"instance": gt, "categories": gcat, "edges": [(3, 4, "ends_with"), (0, 1, "adjacent")]},
                   {"instance": pred, "categories": pcat, "edges": [(11, 10, "adjacent")]})
    c = rep["categories"]
    assert (c["door"]["tp"], c["door"]["fp"], c["door"]["fn"]) == (1, 0, 0)
    assert (c["light"]["tp"], c["light"]["fp"], c["light"]["fn"]) == (1, 1, 1)
    assert (c["vent"]["tp"], c["vent"]["fp"], c["vent"]["fn"]) == (0, 1, 0)
    assert (c["valve"]["tp"], c["valve"]["fn"]) == (0, 1)
    assert rep["total"]["tp"] == 3 and rep["total"]["fp"] == 2 and rep["total"]["fn"] == 2
    assert rep["topology"]["found"] == 1 and rep["topology"]["total"] == 2
    assert "TOTAL" in format_table(rep)


def test_load_gt_from_instance_point_lists(tmp_path):
    p = tmp_path / "gt.json"
    p.write_text(json.dumps({"instances": [{"id": 0, "category": "door", "points": [0, 1, 2]},
                                           {"id": 1, "category": "wall", "points": [5]}],
                             "topology": [{"a": 0, "b": 1, "relation": "attached_to", "point": [0, 0, 0]}]}))
    gt = load_gt(p, n_points=8)
    assert gt["instance"].tolist() == [0, 0, 0, -1, -1, 1, -1, -1]
    assert gt["edges"] == [(0, 1, "attached_to")]
