"""The order a round takes its candidate operations in: doubt kinds in turn, fixtures before surfaces."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from asbuilt.orchestrator.lifting import Evidence, InstanceMap
from asbuilt.orchestrator.operations import OperationPlanning
from asbuilt.orchestrator.settings import LoopSettings


def _planner():
    imap = InstanceMap(40)
    ids = {}
    for k, (label, score, prob) in enumerate([("light", 0.9, 0.85), ("door", 0.9, 0.5), ("wall", 0.9, 0.6),
                                              ("pipe", 0.9, 0.7)]):
        ids[label], _ = imap.add_observation(np.arange(10 * k, 10 * k + 10), Evidence(k, 0, score, label, prob, 10))
    return SimpleNamespace(imap=imap, loop=LoopSettings()), ids


def _focus(inst_id: int) -> dict:
    return {"key": f"instance:{inst_id}", "op": {"kind": "focus", "instance_id": inst_id, "target": [0, 0, 0]}}


def test_kinds_of_doubt_take_turns_and_ambiguous_fixtures_come_before_surfaces():
    planner, ids = _planner()
    end = {"key": f"end:{ids['pipe']}:0", "op": {"kind": "focus", "instance_id": ids["pipe"], "target": [0, 0, 0]}}
    cands = [_focus(ids["wall"]), _focus(ids["light"]), _focus(ids["door"]), end]
    order = [c["key"] for c in OperationPlanning._interleave(planner, cands)]
    assert order[0] == end["key"], "dangling ends come first in each turn"
    looks = [k for k in order if k.startswith("instance:")]
    assert looks == [f"instance:{ids['light']}", f"instance:{ids['door']}", f"instance:{ids['wall']}"], (
        "the light and the door in the reasoner's order, both before the wall")
    pan = {"key": f"instance:{ids['wall']}", "op": {"kind": "pan", "instance_id": ids["wall"], "target": [0, 0, 0]}}
    order = [c["key"] for c in OperationPlanning._interleave(planner, [pan, _focus(ids["door"])])]
    assert order == [f"instance:{ids['door']}", pan["key"]], "a pan along a wall comes after every other candidate"
