"""Token isolation: a project's token never sees another project's scans, jobs or files (404, not 403)."""

from __future__ import annotations

import httpx

from gateway_testkit import new_scan, wait_status

A = {"Authorization": "Bearer token-alpha-123"}
B = {"Authorization": "Bearer token-bravo-456"}


def test_tokens_isolate_projects(start_gateway, start_proc, tmp_path) -> None:
    from conftest import orchestrator_double_args

    start_proc(orchestrator_double_args(tmp_path / "orch"), name="orch")
    gw = start_gateway(ASBUILT_TOKENS="token-alpha-123=alpha,token-bravo-456=bravo")
    with httpx.Client(base_url=gw.url, timeout=10) as c:
        assert c.get("/v1/jobs").status_code == 401
        assert c.get("/v1/jobs", headers={"Authorization": "Bearer wrong-token-000"}).status_code == 401
        assert c.get("/v1/jobs", headers={"Authorization": "Basic abc"}).status_code == 401
        assert c.get("/livez").status_code == 200

        scan = new_scan(c, tmp_path / "a", headers=A)
        assert c.get(f"/v1/scans/{scan}", headers=A).status_code == 200
        assert c.get(f"/v1/scans/{scan}", headers=B).status_code == 404
        r = c.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan}}, headers=B)
        assert r.status_code == 404

        job = c.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan}}, headers=A).json()["jobID"]
        wait_status(c, job, ("successful",), headers=A)
        for path in (f"/v1/jobs/{job}", f"/v1/jobs/{job}/events", f"/v1/jobs/{job}/results", f"/v1/jobs/{job}/results/model.ifc"):
            assert c.get(path, headers=B).status_code == 404, path
            assert c.get(path, headers=A).status_code == 200, path
        assert c.delete(f"/v1/jobs/{job}", headers=B).status_code == 404
        assert c.get("/v1/jobs", headers=B).json()["jobs"] == []
        assert [j["jobID"] for j in c.get("/v1/jobs", headers=A).json()["jobs"]] == [job]
        same_files = new_scan(c, tmp_path / "a", headers=B)
        assert same_files != scan


def test_non_loopback_without_tokens_refuses_to_start(tmp_path, monkeypatch, capsys) -> None:
    from asbuilt.gateway.main import main

    monkeypatch.setenv("ASBUILT_GATEWAY_HOST", "0.0.0.0")
    monkeypatch.setenv("ASBUILT_DATA_DIR", str(tmp_path))
    monkeypatch.delenv("ASBUILT_TOKENS", raising=False)
    assert main() == 2
    err = capsys.readouterr().err
    assert "not a loopback address" in err and "ASBUILT_TOKENS" in err
    monkeypatch.setenv("ASBUILT_TOKENS", "short=p")
    assert main() == 2
    assert "shorter than 8" in capsys.readouterr().err
