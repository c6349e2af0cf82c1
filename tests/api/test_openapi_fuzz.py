"""schemathesis against the app's own OpenAPI schema: no 5xx, every response as documented.

Plans carry rules a schema cannot state (a grid or a trial, the safety limits), so a
schema-valid plan may rightly be refused: the check that every schema-valid request
is accepted is left out; every other check runs. The server runs over a disconnected rig, so no generated request can start the twin or a
campaign; submissions reach validation, the safety check's refusal path and the 409
for a rig that is not connected. The live event stream never ends and is left out, and so
is starting a coil acquisition, which opens whatever serial ports its request names.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import positive_data_acceptance

from rig.api.service import RigService
from tests.api.conftest import TOKEN, serve

EXAMPLES_PER_OPERATION = 25


@pytest.fixture(scope="module")
def live_schema(tmp_path_factory):
    live = serve(RigService("sim", tmp_path_factory.mktemp("api-fuzz")))
    schema = schemathesis.openapi.from_url(f"{live.url}/openapi.json")
    yield (schema.exclude(path="/events").exclude(path="/rig/connect", method="POST")
           .exclude(path="/acquisitions/coil", method="POST"))
    live.stop()


def test_no_server_error_and_responses_match_the_schema(live_schema):
    operations = [result.ok() for result in live_schema.get_all_operations()]
    assert len(operations) >= 15
    for operation in operations:

        @given(case=operation.as_strategy())
        @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None)
        def call(case):
            case.call_and_validate(
                headers={"Authorization": f"Bearer {TOKEN}"}, excluded_checks=[positive_data_acceptance], timeout=30
            )

        call()
