"""Property-based fuzzing from the OpenAPI schema: no request makes the server fail (5xx), every
answer is one the schema declares (status code, content type, headers, body), and what the schema
rules out is refused."""

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import CHECKS as ALL_CHECKS

from tests.api.conftest import make_client
from tests.live import free_port

# Hundreds to thousands of requests per database: make test-fast leaves it out.
pytestmark = pytest.mark.fuzz

SKIP = {("GET", "/api/jobs/{job_id}/events")}  # a stream that stays open while its job runs
# Every check schemathesis has but one: "a request the schema allows is accepted" cannot hold for
# rules the OpenAPI document has no words for (a joint's limits depend on the arm named beside it,
# an image must decode, a template's demos must exist, a job's params depend on its kind); each of
# those is a 4xx naming the rule, which the other checks hold to the schema.
CHECKS = [check for check in ALL_CHECKS.get_all() if check.__name__ != "positive_data_acceptance"]


def test_no_request_makes_the_server_fail_or_answer_off_schema(tmp_path):
    with make_client(
        tmp_path,
        workers=0,
        example=True,
        view=True,
        viser_port=free_port(),
        allowed_hosts=["testserver"],
        robot_connect_s=0.5,  # each connect to a made-up robot waits this long
    ) as client:
        schema = schemathesis.openapi.from_asgi("/openapi.json", client.app)
        checked, failures = 0, []
        for result in schema.get_all_operations():
            operation = result.ok()
            if (operation.method.upper(), operation.path) in SKIP:
                continue

            @given(case=operation.as_strategy() | operation.as_strategy(GenerationMode.NEGATIVE))
            @settings(
                max_examples=8, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck)
            )
            def conforms(case):
                case.call_and_validate(checks=CHECKS)

            try:
                conforms()
            except (Exception, BaseExceptionGroup) as failure:  # gather every failure, then report them all
                failures.append(f"{operation.method.upper()} {operation.path}: {str(failure)[:600]}")
            checked += 1
        assert not failures, "\n\n".join(failures)
        assert checked >= 30
