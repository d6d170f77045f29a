"""An in-process gateway on a real zenoh peer session (no router needed), and services beside it."""

from __future__ import annotations

import threading

import pytest
from fastapi.testclient import TestClient

from services.common.bus import BusOptions, open_session
from services.gateway.main import create_app
from services.gateway.settings import GatewaySettings
from services.gateway.state import GatewayState

ECHO = {"echo": "tests.common.echo_service:EchoNode"}


@pytest.fixture
def bus_session():
    """A lone peer: publishers, queryables and subscribers of this process reach each other."""
    s = open_session(BusOptions(connect=[], listen=["tcp/127.0.0.1:0"]))
    yield s
    s.close()


def make_settings(tmp_path, **kw) -> GatewaySettings:
    kw.setdefault("extra_services", ECHO)
    kw.setdefault("ack_timeout_s", 1.0)
    return GatewaySettings(state_dir=tmp_path / "state", api_token="t" * 24, **kw)


@pytest.fixture
def gateway(tmp_path, bus_session):
    """(client, state): the app with its state on ``bus_session``; the token is 't' * 24."""
    state = GatewayState.open(make_settings(tmp_path, required_services=["echo"]), BusOptions(connect=[]),
                              session=bus_session)
    app = create_app(state=state)
    with TestClient(app) as client:
        yield client, state
    state.close()


class InProcessService:
    """A Service subclass running its loop on a thread, on the test's session."""

    def __init__(self, service):
        self.service = service
        self.thread = threading.Thread(target=service.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self.service

    def __exit__(self, *exc):
        self.service.stop()
        self.thread.join(timeout=5)


AUTH = {"Authorization": "Bearer " + "t" * 24}
