"""Processes and jobs through real HTTP against the orchestrator test double: lifecycle, SSE, results,
validation, idempotency, dismissal, IFC and BCF read back with their libraries."""

from __future__ import annotations

import io
import json
import time
import zipfile
from xml.etree import ElementTree as ET

import pytest

from gateway_testkit import new_scan, sse_events, wait_status


@pytest.fixture(scope="module")
def scan_id(stack, tmp_path_factory) -> str:
    return new_scan(stack.client, tmp_path_factory.mktemp("scan"))


def _execute(stack, inputs: dict, process: str = "segment", headers: dict | None = None):
    return stack.client.post(f"/v1/processes/{process}/execution", json={"inputs": inputs}, headers=headers or {})


def test_processes_list_segment_only(stack) -> None:
    body = stack.client.get("/v1/processes").json()
    assert [p["id"] for p in body["processes"]] == ["segment"]
    desc = stack.client.get("/v1/processes/segment").json()
    assert "scan" in desc["inputs"] and desc["inputs"]["scan"]["minOccurs"] == 1
    assert stack.client.get("/v1/processes/localise").status_code == 501
    assert stack.client.get("/v1/processes/nope").status_code == 404


def test_unknown_process_is_404_problem(stack, scan_id) -> None:
    r = _execute(stack, {"scan": scan_id}, process="teleport")
    assert r.status_code == 404
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["type"].endswith("no-such-process")


@pytest.mark.parametrize(
    "inputs, where",
    [
        ({}, "scan"),
        ({"scan": "x", "vocabulary": []}, "vocabulary"),
        ({"scan": "x", "vocabulary": ["a", "A"]}, "duplicate"),
        ({"scan": "x", "target_block": {"min": [0, 0, 0], "max": [1, -1, 1]}}, "below"),
        ({"scan": "x", "target_block": {"min": [0, 0], "max": [1, 1, 1]}}, "min"),
        ({"scan": "x", "mask_score_min": 2}, "mask_score_min"),
        ({"scan": "x", "colour": "red"}, "colour"),
    ],
)
def test_invalid_inputs_are_422(stack, inputs, where) -> None:
    r = _execute(stack, inputs)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["status"] == 422
    assert where in r.text


def test_unknown_scan_is_404(stack) -> None:
    r = _execute(stack, {"scan": "scan-doesnotexist"})
    assert r.status_code == 404
    assert "scan" in r.json()["detail"]


def test_job_runs_to_success_with_events_results_ifc_bcf(stack, scan_id, tmp_path) -> None:
    import ifcopenshell
    import ifcopenshell.util.element

    vocab = ["wall", "pipe", "sprinkler", "basin"]
    r = _execute(stack, {"scan": scan_id, "vocabulary": vocab})
    assert r.status_code == 201, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['jobID']}"
    assert job["status"] in ("accepted", "running") and job["processID"] == "segment"
    early = stack.client.get(f"/v1/jobs/{job['jobID']}/results")
    if early.status_code == 404:
        assert early.json()["type"].endswith("result-not-ready")

    events = sse_events(stack.client, job["jobID"])
    kinds = [e["event"] for e in events]
    assert "progress" in kinds and "trace" in kinds
    assert events[-1]["event"] == "status" and events[-1]["data"]["status"] == "successful"
    assert events[-1]["data"]["data"]["final"] is True
    seqs = [int(e["id"]) for e in events]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    progress = [e["data"]["progress"] for e in events if e["event"] == "progress"]
    assert progress == sorted(progress)

    logged = [json.loads(line) for line in stack.gateway.output().splitlines() if line.startswith("{")]
    assert any(rec.get("job_id") == job["jobID"] and rec["msg"] == "job submitted" for rec in logged)

    resumed = sse_events(stack.client, job["jobID"], last_event_id=str(seqs[2]))
    assert [int(e["id"]) for e in resumed] == seqs[3:]

    status = stack.client.get(f"/v1/jobs/{job['jobID']}").json()
    assert status["status"] == "successful" and status["progress"] == 100
    assert status["started"] and status["finished"] and status["finished"] >= status["started"]
    assert any(link["href"].endswith("/results") for link in status["links"])

    listing = stack.client.get(f"/v1/jobs/{job['jobID']}/results").json()
    names = {item["name"] for item in listing["results"]}
    assert {"labelled.ply", "segments.json", "scene_graph.json", "trace.json", "alignment.json", "report.html",
            "model.ifc", "review.bcf"} <= names
    segments = stack.client.get(f"/v1/jobs/{job['jobID']}/results/segments.json").json()
    assert segments["labels"] == vocab

    ifc_bytes = stack.client.get(f"/v1/jobs/{job['jobID']}/results/model.ifc").content
    (tmp_path / "model.ifc").write_bytes(ifc_bytes)
    model = ifcopenshell.open(str(tmp_path / "model.ifc"))
    assert model.schema == "IFC4"
    assert len(model.by_type("IfcBuildingStorey")) == 1
    by_class = {e.is_a(): e for e in model.by_type("IfcElement")}
    assert set(by_class) == {"IfcWall", "IfcPipeSegment", "IfcFireSuppressionTerminal", "IfcSanitaryTerminal"}
    assert by_class["IfcFireSuppressionTerminal"].PredefinedType == "SPRINKLER"
    assert by_class["IfcSanitaryTerminal"].PredefinedType == "WASHHANDBASIN"
    pset = ifcopenshell.util.element.get_psets(by_class["IfcWall"])["Asbuilt_Detection"]
    assert pset["Status"] == "flagged" and pset["Confidence"] == pytest.approx(0.5)

    bcf = zipfile.ZipFile(io.BytesIO(stack.client.get(f"/v1/jobs/{job['jobID']}/results/review.bcf").content))
    assert ET.fromstring(bcf.read("bcf.version")).get("VersionId") == "3.0"
    markups = [n for n in bcf.namelist() if n.endswith("markup.bcf")]
    assert len(markups) == sum(1 for i in segments["instances"] if i["status"] == "flagged") == 1
    topic = ET.fromstring(bcf.read(markups[0])).find("Topic")
    flagged = next(i for i in segments["instances"] if i["status"] == "flagged")
    assert topic.findtext("Description").startswith(flagged["hypothesis"])
    folder = markups[0].split("/")[0]
    assert bcf.read(f"{folder}/snapshot.png").startswith(b"\x89PNG")
    vp = ET.fromstring(bcf.read(f"{folder}/viewpoint.bcfv"))
    guid = vp.find("Components/Selection/Component").get("IfcGuid")
    assert model.by_guid(guid).is_a() == "IfcWall"
    assert float(vp.findtext("PerspectiveCamera/FieldOfView")) > 0


def test_results_of_unknown_name_and_traversal_are_404(stack, scan_id) -> None:
    job = _execute(stack, {"scan": scan_id}).json()
    wait_status(stack.client, job["jobID"], ("successful",))
    assert stack.client.get(f"/v1/jobs/{job['jobID']}/results/nothing.txt").status_code == 404
    assert stack.client.get(f"/v1/jobs/{job['jobID']}/results/..%2Fgateway.sqlite3").status_code == 404


def test_failed_job_ends_failed_with_reason(stack, scan_id) -> None:
    job = _execute(stack, {"scan": scan_id, "seed": 13}).json()
    body = wait_status(stack.client, job["jobID"], ("successful", "failed"))
    assert body["status"] == "failed"
    assert "told to fail" in body["message"]
    assert body["finished"] is not None
    r = stack.client.get(f"/v1/jobs/{job['jobID']}/results")
    assert r.status_code == 404 and r.json()["type"].endswith("no-results")
    refused = _execute(stack, {"scan": scan_id, "seed": 99}).json()
    body = wait_status(stack.client, refused["jobID"], ("successful", "failed"), timeout_s=5)
    assert body["status"] == "failed" and "refused" in body["message"] and "seed 99" in body["message"]


def test_dismiss_running_job_cancels_it(stack, scan_id) -> None:
    job = _execute(stack, {"scan": scan_id, "max_views": 3}).json()
    wait_status(stack.client, job["jobID"], ("running",))
    early = stack.client.get(f"/v1/jobs/{job['jobID']}/results/segments.json")
    assert early.status_code == 404 and early.json()["type"].endswith("result-not-ready")
    r = stack.client.delete(f"/v1/jobs/{job['jobID']}")
    assert r.status_code == 200
    assert r.json()["status"] == "dismissed"
    events = sse_events(stack.client, job["jobID"])
    assert events[-1]["data"]["status"] == "dismissed"
    assert stack.client.get(f"/v1/jobs/{job['jobID']}/results").status_code == 404
    checkpoint = stack.tmp / "orch" / f"{job['jobID']}.json"
    deadline = time.monotonic() + 10
    while json.loads(checkpoint.read_text())["status"] != "dismissed":
        assert time.monotonic() < deadline, "the orchestrator never got the cancel"
        time.sleep(0.1)
    listed = stack.client.get("/v1/jobs", params={"status": "dismissed"}).json()["jobs"]
    assert job["jobID"] in [j["jobID"] for j in listed]


def test_idempotency_key(stack, scan_id) -> None:
    first = _execute(stack, {"scan": scan_id, "vocabulary": ["door"]}, headers={"Idempotency-Key": "k-1"})
    again = _execute(stack, {"scan": scan_id, "vocabulary": ["door"]}, headers={"Idempotency-Key": "k-1"})
    assert first.status_code == again.status_code == 201
    assert first.json()["jobID"] == again.json()["jobID"]
    other = _execute(stack, {"scan": scan_id, "vocabulary": ["window"]}, headers={"Idempotency-Key": "k-1"})
    assert other.status_code == 422
    assert other.json()["type"].endswith("idempotency-key-reused")
    fresh = _execute(stack, {"scan": scan_id, "vocabulary": ["door"]}, headers={"Idempotency-Key": "k-2"})
    assert fresh.json()["jobID"] != first.json()["jobID"]


def test_unknown_job_is_404(stack) -> None:
    for method, path in [("GET", "/v1/jobs/job-x"), ("DELETE", "/v1/jobs/job-x"), ("GET", "/v1/jobs/job-x/events"),
                         ("GET", "/v1/jobs/job-x/results"), ("GET", "/v1/jobs/job-x/results/model.ifc")]:
        r = stack.client.request(method, path)
        assert r.status_code == 404, (method, path)
        assert r.headers["content-type"].startswith("application/problem+json")


def test_metrics_expose_requests_and_jobs(stack) -> None:
    stack.client.get("/v1/jobs")
    text = stack.client.get("/metrics").text
    assert 'asbuilt_gateway_requests_total{method="GET",route="/v1/jobs",status="200"}' in text
    assert "asbuilt_gateway_request_seconds_bucket" in text
    assert 'asbuilt_gateway_jobs{status="successful"}' in text
    assert "asbuilt_gateway_queue_length" in text
    assert stack.client.get("/docs").status_code == 200
    assert "/v1/scans" in stack.client.get("/openapi.json").json()["paths"]
