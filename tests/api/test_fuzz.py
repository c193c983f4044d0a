"""Property-based fuzzing from the OpenAPI schema: no request makes the server fail (5xx)."""

import schemathesis
from hypothesis import HealthCheck, given, settings

from server.live import free_port
from tests.api.conftest import make_client

SKIP = {("GET", "/api/jobs/{job_id}/events")}  # a stream that stays open while its job runs


def test_no_request_makes_the_server_fail(tmp_path):
    with make_client(
        tmp_path, workers=0, example=True, view=True, viser_port=free_port(), allowed_hosts=["testserver"]
    ) as client:
        schema = schemathesis.openapi.from_asgi("/openapi.json", client.app)
        checked = 0
        for result in schema.get_all_operations():
            operation = result.ok()
            if (operation.method.upper(), operation.path) in SKIP:
                continue

            @given(case=operation.as_strategy())
            @settings(
                max_examples=8, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck)
            )
            def no_server_error(case):
                response = case.call()
                assert response.status_code < 500, (
                    f"{case.method} {case.path}: {response.status_code} {response.text[:300]}"
                )

            no_server_error()
            checked += 1
        assert checked >= 30
