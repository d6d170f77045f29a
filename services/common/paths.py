"""Where lostcargo keeps state on a node (config store, token, caches)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def state_dir() -> Path:
    """``$LOSTCARGO_STATE_DIR``, else ``$XDG_STATE_HOME/lostcargo``, else ``~/.local/state/lostcargo``."""
    explicit = os.environ.get("LOSTCARGO_STATE_DIR")
    if explicit:
        path = Path(explicit)
    else:
        base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
        path = Path(base) / "lostcargo"
    path.mkdir(parents=True, exist_ok=True)
    return path
