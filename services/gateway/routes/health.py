"""Liveness (the process answers) and readiness (every required service alive, frames flowing)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from services import registry
from services.gateway.deps import ObserverDep, StateDep

router = APIRouter(tags=["health"])


def required_services(configured: list[str] | None) -> list[str]:
    if configured is not None:
        return list(configured)
    return [name for name, spec in registry.PROCESSES.items() if spec.required]


@router.get("/livez", summary="the gateway process is serving")
async def livez() -> dict[str, bool]:
    return {"ok": True}


@router.get("/readyz", summary="200 once every required service is alive and frames flow, 503 before",
            responses={503: {"description": "not ready; the body says what is missing"}})
def readyz(state: StateDep, observer: ObserverDep) -> JSONResponse:
    required = required_services(state.settings.required_services)
    services = observer.services()
    down = [name for name in required if not services.get(name, {}).get("up")]
    flowing, why = frames_flowing(observer, required, state.settings.frames_stale_s)
    ready = not down and flowing
    body: dict[str, Any] = {"ready": ready, "required": required, "down": down, "frames_flowing": flowing,
                            "frames": why}
    return JSONResponse(body, status_code=200 if ready else 503)


def frames_flowing(observer, required: list[str], stale_s: float) -> tuple[bool, str]:
    """A fused frame at most ``stale_s`` old when fusion is required; else every required service
    reports work in its newest status."""
    if "fusion" in required:
        age = observer.pipeline()["last_fused_age_s"]
        if age is not None and age <= stale_s:
            return True, f"last fused frame {age:.2f} s ago"
        return False, "no fused frame yet" if age is None else f"last fused frame {age:.1f} s ago"
    idle = []
    latest = {}
    for inst in observer.instances():
        if inst["up"]:
            latest.setdefault(inst["service"], inst)
    for name in required:
        inst = latest.get(name)
        if inst is None or not ((inst.get("frames_out") or 0) > 0 or (inst.get("frames_in") or 0) > 0):
            idle.append(name)
    if idle:
        return False, f"no frames through {', '.join(idle)} yet"
    return True, "every required service has handled frames"
