"""GET /status: every service instance, from liveliness tokens and status messages."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter

from services.gateway.deps import ObserverDep

router = APIRouter(tags=["status"])


@router.get("/status", summary="up/down, counters, latencies, config revision and restarts of every instance")
def get_status(observer: ObserverDep) -> dict[str, Any]:
    return {
        "stamp_ns": time.time_ns(),
        "services": observer.services(),
        "instances": observer.instances(),
        "pipeline": observer.pipeline(),
    }
