"""GET /status: every service instance, from liveliness tokens and status messages."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from services.gateway.deps import StateDep

router = APIRouter(tags=["status"])


@router.get("/status", summary="up/down, counters, latencies, config revision and restarts of every instance",
            response_class=Response, responses={200: {"content": {"application/json": {}}}})
async def get_status(state: StateDep) -> Response:
    # prepared bytes, re-encoded once per bus update (services.gateway.prepared); ``stamp_ns`` says when
    return Response(state.status_body.get(), media_type="application/json", headers={"Cache-Control": "no-store"})
