"""Gateway settings refuse unsafe values."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from services.gateway.settings import GatewaySettings


def test_loopback_by_default_and_remote_only_when_allowed(tmp_path, monkeypatch):
    monkeypatch.delenv("LOSTCARGO_API_TOKEN", raising=False)
    assert GatewaySettings(state_dir=tmp_path).http_host == "127.0.0.1"
    with pytest.raises(ValidationError, match="not a loopback address"):
        GatewaySettings(state_dir=tmp_path, http_host="0.0.0.0")
    assert GatewaySettings(state_dir=tmp_path, http_host="0.0.0.0", allow_remote=True).http_host == "0.0.0.0"
    assert GatewaySettings(state_dir=tmp_path, http_host="::1").http_host == "::1"


def test_short_token_from_the_environment_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("LOSTCARGO_API_TOKEN", "abc")
    with pytest.raises(ValidationError, match="at least 16"):
        GatewaySettings(state_dir=tmp_path)
    monkeypatch.setenv("LOSTCARGO_API_TOKEN", "a" * 16)
    assert GatewaySettings(state_dir=tmp_path).api_token.get_secret_value() == "a" * 16


def test_state_dir_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("LOSTCARGO_STATE_DIR", str(tmp_path / "here"))
    s = GatewaySettings()
    assert s.db_path == tmp_path / "here" / "gateway.sqlite" and s.token_path == tmp_path / "here" / "api_token"
