"""The reasoner process over a real zenoh router: health, a reasoning round, VLM answers fed back, bad input."""

from __future__ import annotations


import numpy as np
import pytest

from asbuilt.core import keys
from asbuilt.core.errors import InputError
from asbuilt.core.messages.jobs import Empty
from asbuilt.core.messages.reasoner import InstanceInput, ReasonRequest, SiteContext
from asbuilt.core.testing import service_process


@pytest.fixture
def reasoner_process(zenoh_router):
    with service_process("reasoner", {"ASBUILT_LOG_LEVEL": "WARNING"}, timeout_s=20) as (_proc, bus):
        yield bus


def test_reasoner_serves_rounds_over_zenoh(reasoner_process, rng, geo):
    bus = reasoner_process
    health = bus.request(keys.HEALTH.at(service="reasoner"), Empty(), timeout_s=5)
    assert health.service == "reasoner" and "reason" in health.capabilities
    a = geo.pipe(rng, [0.0, 0, 2.5], [1.0, 0, 2.5], 0.03).astype(np.float32)
    b = geo.pipe(rng, [1.3, 0, 2.5], [2.3, 0, 2.5], 0.03).astype(np.float32)
    req = ReasonRequest(instances=[geo.instance(1, "pipe", a), geo.instance(2, "pipe", b)],
                        site=SiteContext(floor_z=0.0, ceiling_z=3.0), job_id="j1")
    res = bus.request(keys.REASON, req, timeout_s=20)
    assert {n.id for n in res.graph.nodes} == {1, 2}
    assert res.graph.nodes[0].primitive["kind"] == "cylinder"
    [q] = [q for q in res.questions if q.check == "continuity"]
    assert not res.consistent and res.steps
    res2 = bus.request(keys.REASON, req.model_copy(update={"verified": {q.id: True}}), timeout_s=20)
    assert [e.relation for e in res2.graph.edges] == ["connects"]
    assert res2.graph.edges[0].evidence["verified"] is True


def test_reasoner_refuses_malformed_points_with_a_typed_error(reasoner_process):
    bad = InstanceInput.model_construct(id=1, label="pipe", label_probability=0.9, mask_score=0.9,
                                        points=np.zeros((5, 2)), views=[])
    req = ReasonRequest.model_construct(instances=[bad], cameras=[], site=SiteContext(), verified={}, job_id="")
    with pytest.raises(InputError, match=r"points must be \(M, 3\)"):
        reasoner_process.request(keys.REASON, req, timeout_s=10)
