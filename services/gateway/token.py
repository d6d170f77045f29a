"""The API token: from ``LOSTCARGO_API_TOKEN``, else generated once into a file only its owner can read."""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

TOKEN_ENV = "LOSTCARGO_API_TOKEN"


class TokenFileError(RuntimeError):
    pass


def ensure_token_file(path: Path) -> str:
    """Read the token at ``path``, creating it (mode 0600, dir 0700) when absent.

    A token file that others can read is refused: it would let anyone on the machine change
    the configuration of a running vehicle.
    """
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:
            raise TokenFileError(f"token file {path} has mode {mode:o}; it must be readable by its owner only "
                                 f"(chmod 600 {path})") from None
        token = path.read_text().strip()
        if len(token) < 16:
            raise TokenFileError(f"token file {path} holds fewer than 16 characters") from None
        return token
    token = secrets.token_urlsafe(32)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token


def resolve_token(env_token: str | None, path: Path) -> tuple[str, str]:
    """The token and where it came from (``env`` or the file path)."""
    if env_token:
        return env_token, TOKEN_ENV
    return ensure_token_file(path), str(path)
