"""Fuzz the gateway from its own OpenAPI schema (schemathesis): whatever comes, never a 500.

/stream is left out: it is an endless event stream by design (its bounded form is tested in
test_api). Requests carry the token so the write path is exercised past authentication.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from services.common.bus import BusOptions, open_session
from services.gateway.main import create_app
from services.gateway.state import GatewayState
from tests.gateway.conftest import AUTH, make_settings


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory):
    session = open_session(BusOptions(connect=[], listen=["tcp/127.0.0.1:0"]))
    state = GatewayState.open(make_settings(tmp_path_factory.mktemp("fuzz"), ack_timeout_s=0.05),
                              BusOptions(connect=[]), session=session)
    app = create_app(state=state)
    app.state.gateway = state  # the ASGI transport of schemathesis may not run the lifespan
    yield app
    state.close()
    session.close()


def documented_5xx(op) -> set[int]:
    return {int(code) for code in op.definition.raw.get("responses", {}) if code.isdigit() and int(code) >= 500}


def test_no_server_errors(fuzz_app):
    # schemathesis' own pytest plugin does not run under this pytest; drive its strategies directly
    schema = schemathesis.openapi.from_asgi("/openapi.json", fuzz_app).exclude(path="/stream")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert {op.path for op in operations} >= {"/status", "/config/{service}", "/frames/latest.jpg", "/metrics"}
    failures = []
    for op in operations:
        try:
            _fuzz(op, documented_5xx(op))()
        except Exception as exc:  # noqa: BLE001 - gather every operation's failure, then report
            failures.append(f"{op.method.upper()} {op.path}: {exc}")
    assert not failures, "\n".join(failures)


def _fuzz(op, documented: set[int]):
    @given(case=op.as_strategy())
    @settings(max_examples=25, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    def run(case):
        response = case.call(headers=AUTH)
        # 503 (/readyz) and 504 (no ack) are answers the schema documents; anything else 5xx is a bug
        assert response.status_code < 500 or response.status_code in documented, (
            f"{response.status_code} {response.text[:300]} for {case.method} {case.formatted_path} "
            f"body={getattr(case, 'body', None)!r} query={case.query!r}")

    return run
