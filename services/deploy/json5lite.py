"""Read the JSON5 subset our zenoh configs are written in, without a json5 dependency.

Supported on top of JSON: ``//`` line comments, unquoted identifier keys, trailing commas, and
double-quoted strings (single quotes, hex numbers and multi-line strings are not). zenoh itself
reads full JSON5; this reader exists so tests and the ACL generator can inspect our files.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

_TOKEN = re.compile(r'"(?:\\.|[^"\\])*"|//[^\n]*|/\*.*?\*/|[A-Za-z_$][A-Za-z0-9_$]*(?=\s*:)|,(?=\s*[}\]])', re.S)


def loads(text: str) -> Any:
    """Parse JSON5-subset ``text``; raises ``ValueError`` naming the line on a syntax error."""

    def fix(match: re.Match) -> str:
        tok = match.group(0)
        if tok.startswith('"'):
            return tok
        if tok.startswith("//") or tok.startswith("/*"):
            return " " * len(tok) if "\n" not in tok else "\n" * tok.count("\n")
        if tok == ",":
            return ""
        return json.dumps(tok)

    plain = _TOKEN.sub(fix, text)
    try:
        return json.loads(plain)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON5 (our subset) at line {exc.lineno}: {exc.msg}") from None


def load(path: str | Path) -> Any:
    path = Path(path)
    try:
        return loads(path.read_text())
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def dumps(obj: Any, header: str = "") -> str:
    """JSON (valid JSON5) with ``header`` as ``//`` comment lines on top."""
    lines = [f"// {ln}".rstrip() for ln in header.splitlines()] if header else []
    return "\n".join([*lines, json.dumps(obj, indent=2)]) + "\n"
