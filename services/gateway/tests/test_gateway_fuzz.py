"""Property-based fuzzing of the gateway's OpenAPI schema with schemathesis: no request may get a 5xx."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, Phase, given, settings

schemathesis = pytest.importorskip("schemathesis")

SKIP = {("GET", "/v1/jobs/{job_id}/events")}
"""The event stream stays open while a job runs; it has its own tests."""


def test_no_server_errors_on_any_operation(stack) -> None:
    schema = schemathesis.openapi.from_url(f"{stack.url}/openapi.json")
    checked = []
    for result in schema.get_all_operations():
        op = result.ok()
        if (op.method.upper(), op.path) in SKIP:
            continue

        @given(case=op.as_strategy())
        @settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None,
                  phases=[Phase.explicit, Phase.generate])
        def check(case) -> None:
            response = case.call(base_url=stack.url, timeout=10)
            assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:300]}"
            if response.status_code >= 400:
                ctype = (response.headers.get("content-type") or [""])[0]
                assert ctype.startswith("application/problem+json"), response.text[:200]

        check()
        checked.append((op.method.upper(), op.path))
    assert ("POST", "/v1/processes/{process}/execution") in checked and ("POST", "/v1/scans") in checked
