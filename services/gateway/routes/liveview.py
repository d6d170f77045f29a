"""GET /: the live view page (plain HTML and JS served from ``static/``, no build step)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

STATIC = Path(__file__).resolve().parents[1] / "static"

router = APIRouter(tags=["live view"])


@router.get("/", response_class=FileResponse, summary="the live view page",
            responses={200: {"content": {"text/html": {}}}})
def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html", headers={"Cache-Control": "no-store"})
