"""Durability: SIGKILL of the gateway or of the orchestrator mid-job, restart, and the job still ends properly."""

from __future__ import annotations

import time

import httpx

from conftest import orchestrator_double_args
from gateway_testkit import new_scan, sse_events, wait_status


def _start_job(client, tmp_path) -> str:
    scan = new_scan(client, tmp_path / "scan")
    r = client.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan}})
    assert r.status_code == 201
    return r.json()["jobID"]


def test_gateway_sigkill_mid_job_then_restart_job_completes(start_gateway, start_proc, tmp_path) -> None:
    start_proc(orchestrator_double_args(tmp_path / "orch", steps=8, step_s=0.25), name="orch")
    data = tmp_path / "data"
    gw = start_gateway(data_dir=data)
    with httpx.Client(base_url=gw.url, timeout=10) as c:
        job = _start_job(c, tmp_path)
        wait_status(c, job, ("running",))
    gw.kill9()
    time.sleep(1.0)
    gw2 = start_gateway(data_dir=data, port=gw.port)
    with httpx.Client(base_url=gw2.url, timeout=10) as c:
        body = wait_status(c, job, ("successful", "failed"), timeout_s=20)
        assert body["status"] == "successful", body
        events = sse_events(c, job)
        assert events[-1]["data"]["status"] == "successful"
        published = [int(e["id"]) for e in events if not e["data"].get("data", {}).get("final")]
        assert published == list(range(1, len(published) + 1)) and len(published) == 2 * 8 + 1, \
            "the events published while the gateway was down are back-filled from the orchestrator's log"
        assert c.get(f"/v1/jobs/{job}/results/model.ifc").status_code == 200


def test_orchestrator_sigkill_resume_then_gone_for_good_fails_and_queue_limit(start_gateway, start_proc, tmp_path) -> None:
    import json

    state = tmp_path / "orch"
    orch = start_proc(orchestrator_double_args(state, steps=6, step_s=0.3), name="orch")
    gw = start_gateway(ASBUILT_GATEWAY_MAX_SUBMIT_ATTEMPTS="4", ASBUILT_GATEWAY_QUEUE_LIMIT="1")
    with httpx.Client(base_url=gw.url, timeout=10) as c:
        job = _start_job(c, tmp_path)
        wait_status(c, job, ("running",))
        scan = c.get(f"/v1/jobs/{job}").json()["inputs"]["scan"]
        full = c.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan}})
        assert full.status_code == 429
        assert int(full.headers["retry-after"]) > 0
        assert full.json()["type"].endswith("queue-full")

        orch.kill9()
        checkpoint = json.loads((state / f"{job}.json").read_text())
        orch = start_proc(orchestrator_double_args(state, steps=6, step_s=0.3), name="orch2")
        body = wait_status(c, job, ("successful", "failed"), timeout_s=25)
        assert body["status"] == "successful", body
        final = json.loads((state / f"{job}.json").read_text())
        assert final["submits"] == checkpoint["submits"] + 1
        assert final["step"] == 6

        second = c.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan, "seed": 1}}).json()["jobID"]
        wait_status(c, second, ("running",))
        orch.kill9()
        body = wait_status(c, second, ("successful", "failed"), timeout_s=25)
        assert body["status"] == "failed"
        assert "orchestrator" in body["message"] and "4 submissions" in body["message"]
        assert sse_events(c, second)[-1]["data"]["status"] == "failed"
