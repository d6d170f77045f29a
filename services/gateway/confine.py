"""Paths a config change may name: a model file only from the allowed model directories.

A ``model_path`` in a PATCH is resolved exactly as the service will open it (relative paths as
:func:`services.uon.config.resolve_model_path` does; every symlink followed) and refused unless the
result lies inside one of the allowed directories (themselves resolved). The check runs in the
gateway before the change is sent, so the service never sees a path outside them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

# config fields that name a file a service opens
PATH_FIELDS = ("model_path",)
RULE = "path_not_allowed"


class PathRefused(ValueError):
    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field

    def detail(self) -> list[dict[str, Any]]:
        """FastAPI's 422 shape, naming the field and the rule."""
        return [{"loc": ["body", self.field], "msg": str(self), "type": RULE}]


def resolve(path: str) -> Path:
    from services.uon.config import resolve_model_path  # the rule the service opens the file by

    return resolve_model_path(path)


def check_paths(patch: dict[str, Any], allowed_dirs: Iterable[Path]) -> None:
    """Raise :class:`PathRefused` for a path field of ``patch`` that resolves outside ``allowed_dirs``.

    Only fields the patch sets are checked: a value the service already runs (a flag at its start)
    is the operator's choice, not a request's.
    """
    roots = [Path(d).expanduser().resolve() for d in allowed_dirs]
    for field in PATH_FIELDS:
        value = patch.get(field)
        if value is None:
            continue  # absent, or null (back to the default, which ships inside models/)
        if not isinstance(value, str) or not value.strip():
            continue  # the service's model refuses it with its own message
        target = resolve(value)
        if not any(target == root or target.is_relative_to(root) for root in roots):
            shown = ", ".join(str(r) for r in roots) or "(none configured)"
            raise PathRefused(field, f"{field} must resolve, symlinks followed, inside the allowed model "
                                     f"directories ({shown}; setting model_dirs); {value!r} resolves to {target}")
