"""The API token: environment first, else a file only its owner can read, created once."""

from __future__ import annotations

import os
import stat

import pytest

from services.gateway.token import TOKEN_ENV, TokenFileError, ensure_token_file, resolve_token


def test_generated_once_into_an_owner_only_file(tmp_path):
    path = tmp_path / "state" / "api_token"
    first = ensure_token_file(path)
    assert len(first) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert ensure_token_file(path) == first


def test_environment_wins_and_no_file_is_written(tmp_path):
    path = tmp_path / "api_token"
    assert resolve_token("x" * 20, path) == ("x" * 20, TOKEN_ENV)
    assert not path.exists()
    token, where = resolve_token(None, path)
    assert where == str(path) and path.read_text().strip() == token


def test_a_token_file_others_can_read_is_refused(tmp_path):
    path = tmp_path / "api_token"
    path.write_text("y" * 30)
    os.chmod(path, 0o644)
    with pytest.raises(TokenFileError, match="chmod 600"):
        ensure_token_file(path)


def test_a_short_token_file_is_refused(tmp_path):
    path = tmp_path / "api_token"
    path.write_text("short")
    os.chmod(path, 0o600)
    with pytest.raises(TokenFileError, match="fewer than 16"):
        ensure_token_file(path)
