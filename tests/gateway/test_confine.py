"""PATCH /config may name a model file only inside the allowed model directories, symlinks resolved."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from services.common.bus import BusOptions
from services.gateway.confine import RULE, PathRefused, check_paths
from services.gateway.main import create_app
from services.gateway.state import GatewayState
from tests.gateway.conftest import AUTH, make_settings


@pytest.fixture
def models(tmp_path):
    d = tmp_path / "models"
    d.mkdir()
    (d / "ok.onnx").write_bytes(b"not really onnx")
    outside = tmp_path / "outside.onnx"
    outside.write_bytes(b"secret")
    os.symlink(outside, d / "link_out.onnx")
    os.symlink(d / "ok.onnx", d / "link_in.onnx")
    return d


@pytest.fixture
def client(tmp_path, bus_session, models):
    state = GatewayState.open(make_settings(tmp_path, model_dirs=[models], ack_timeout_s=0.3),
                              BusOptions(connect=[]), session=bus_session)
    with TestClient(create_app(state=state)) as c:
        yield c
    state.close()


@pytest.mark.parametrize("where", ["/etc/passwd", "link_out.onnx", "../outside.onnx"])
def test_a_model_outside_the_directory_is_refused_naming_the_rule(client, models, where):
    path = where if where.startswith("/") else str(models / where)
    r = client.patch("/config/uon", json={"model_path": path}, headers=AUTH)
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "model_path"] and err["type"] == RULE
    assert "inside the allowed model directories" in err["msg"] and str(models) in err["msg"]
    assert client.get("/config/history").json() == {"history": []}


@pytest.mark.parametrize("where", ["ok.onnx", "link_in.onnx", "missing.onnx"])
def test_a_model_inside_passes_the_check_and_goes_to_the_service(client, models, where):
    # no uon instance runs here: passing the check means waiting for acknowledgements (504)
    r = client.patch("/config/uon", json={"model_path": str(models / where)}, headers=AUTH)
    assert r.status_code == 504, r.text


def test_relative_paths_resolve_like_the_service_resolves_them(tmp_path, models, monkeypatch):
    monkeypatch.chdir(tmp_path)
    check_paths({"model_path": "models/ok.onnx"}, [models])
    with pytest.raises(PathRefused, match="resolves to"):
        check_paths({"model_path": "models/link_out.onnx"}, [models])
    with pytest.raises(PathRefused):
        check_paths({"model_path": "models/ok.onnx"}, [])  # no directory allowed: nothing is
    check_paths({"gain": 2.0, "model_path": None}, [])  # not set, or back to the default: nothing to check
