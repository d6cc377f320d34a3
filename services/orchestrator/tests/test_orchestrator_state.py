"""The job's event log kept beside its checkpoint: appended per event, read back in order after a crash."""

from __future__ import annotations

import numpy as np

from asbuilt.orchestrator.state import Checkpoint


def test_logged_events_come_back_in_seq_order_after_a_line_cut_short_and_a_resume(tmp_path):
    ck = Checkpoint(tmp_path / "job")
    for seq in (1, 2, 3):
        ck.log_event({"job_id": "j", "seq": seq, "kind": "progress", "data": {"view": np.int64(seq)}})
    with (ck.dir / "events.jsonl").open("a") as f:
        f.write('{"job_id": "j", "seq": 4, "ki')
    ck.log_event({"job_id": "j", "seq": 4, "kind": "trace", "data": {}})
    ck.log_event({"job_id": "j", "seq": 5, "kind": "status", "data": {}})
    assert [e["seq"] for e in ck.events()] == [1, 2, 3, 4, 5]
    assert ck.events()[0]["data"] == {"view": 1}
    assert [e["seq"] for e in ck.events(after=2, limit=2)] == [3, 4]
    assert Checkpoint(tmp_path / "other").events() == []
