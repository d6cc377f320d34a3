"""Checkpoint / resume across a killed orchestrator process, with the real renderer, segmenter, VLM and reasoner;
idempotent JOB_SUBMIT; well-formed result files."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from asbuilt.core import keys
from asbuilt.core.bus import Bus
from asbuilt.core.messages import SceneRef
from asbuilt.core.messages.jobs import JobControl, JobEventsQuery, JobSubmit
from asbuilt.core.settings import BusSettings

pytestmark = pytest.mark.slow


def _state(out: Path) -> dict | None:
    p = out / ".state" / "state.json"
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def _wait(pred, timeout_s: float, what: str, proc=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"orchestrator exited with {proc.returncode} while waiting for {what}")
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def test_killed_orchestrator_resumes_the_job_from_its_checkpoint(backing_services, tiny_site, processes, tmp_path):
    env = {**backing_services, **processes.tiny_loop_env, "ASBUILT_ORCHESTRATOR_JOBS_DIR": str(tmp_path / "jobs")}
    out = tmp_path / "jobs" / "job-resume"
    scene = SceneRef(scan_id="tiny", splat_path=str(tiny_site / "splat.ply"), cloud_path=str(tiny_site / "cloud.ply"))
    submit = JobSubmit(job_id="job-resume", process="segment", inputs={"scan": "tiny", "max_rounds": 2},
                       scene=scene, out_dir=str(out))
    orch = processes.start("orchestrator", env)
    events: list = []
    try:
        with Bus("test", BusSettings(zenoh_connect=[env["ASBUILT_ZENOH_CONNECT"]])) as bus:
            bus.subscribe(keys.JOB_EVENTS.at(job_id="job-resume"), events.append)
            _wait(lambda: "orchestrator" in bus.alive(), 30, "the orchestrator", orch)
            st = bus.request(keys.JOB_SUBMIT, submit, timeout_s=10)
            assert st.job_id == "job-resume" and st.status in ("accepted", "running")
            again = bus.request(keys.JOB_SUBMIT, submit, timeout_s=10)
            assert again.job_id == "job-resume", "a re-submit of a known job returns its state"
            _wait(lambda: (s := _state(out)) and len(s["views"]) >= 1, 120, "the first view checkpoint", orch)
            orch.send_signal(signal.SIGKILL)
            orch.wait(10)
            before = _state(out)
            assert before["status"] == "running" and before["phase"] in ("views", "reason")
            assert before["message"] != "accepted", "a running job's state says what it is doing"
            n_before = len(before["views"])
            seq_before = before["seq"]

            orch = processes.start("orchestrator", env)
            final = _wait(lambda: (s := _state(out)) and s["status"] in ("successful", "failed") and s, 240,
                          "the resumed job to finish", orch)
            assert final["status"] == "successful", final["message"]
            steps = [t["step"] for t in final["trace"]]
            assert "resume" in steps
            assert [v["id"] for v in final["views"][:n_before]] == [v["id"] for v in before["views"]]
            assert [v["id"] for v in final["views"]] == list(range(len(final["views"])))
            assert final["seq"] > seq_before
            st = bus.request(keys.JOB_CONTROL, JobControl(job_id="job-resume", action="status"), timeout_s=10)
            assert st.status == "successful" and "labelled.ply" in st.results
            assert st.last_seq == final["seq"]
            logged = bus.request(keys.JOB_EVENT_LOG, JobEventsQuery(job_id="job-resume"), timeout_s=10).events
            seqs = [e.seq for e in logged]
            assert seqs == sorted(set(seqs)) and seqs[-1] == final["seq"]
            assert {e.seq for e in events} <= set(seqs), "every published event is in the orchestrator's log"
            tail = bus.request(keys.JOB_EVENT_LOG, JobEventsQuery(job_id="job-resume", after=seq_before, limit=5),
                               timeout_s=10).events
            assert [e.seq for e in tail] == [q for q in seqs if q > seq_before][:5]
            resumed_events = [e for e in events if e.seq > seq_before]
            assert resumed_events and all(b.seq > a.seq for a, b in zip(resumed_events, resumed_events[1:]))
    finally:
        processes.close()

    from asbuilt.core.scene import read_cloud
    from asbuilt.core.scene.writers import read_labelled_ply

    xyz, inst, lab, names = read_labelled_ply(out / "labelled.ply")
    cloud = read_cloud(tiny_site / "cloud.ply")
    np.testing.assert_array_equal(xyz, cloud.xyz)
    seg = json.loads((out / "segments.json").read_text())
    assert names == seg["labels"]
    ids = {e["id"]: e for e in seg["instances"]}
    assert set(np.unique(inst[inst >= 0]).tolist()) == set(ids)
    for i, e in ids.items():
        assert e["points"] == int((inst == i).sum())
        assert (lab[inst == i] == seg["labels"].index(e["label"])).all()
        assert e["status"] in ("verified", "flagged")
        if e["status"] == "flagged":
            assert e["hypothesis"] and (out / e["snapshot"]).is_file()
            T = np.asarray(e["camera"]["world_to_camera"])
            assert T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
    assert (lab[inst < 0] == -1).all()
    for name in ("scene_graph.json", "trace.json", "alignment.json"):
        json.loads((out / name).read_text())
    report = (out / "report.html").read_text()
    assert "data:image/png;base64," in report and final["stop"]["reason"].split(":")[0] in report
    align = json.loads((out / "alignment.json").read_text())
    assert align["scale"] == pytest.approx(1.5, rel=0.02)
