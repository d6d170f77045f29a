"""GET/PATCH /config: each service's config model served, validated, delivered and kept."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, HTTPException, Query, status
from fastapi.responses import Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from services.gateway.configurator import NotAcknowledged, Refused, UnknownService, validation_details
from services.gateway.confine import PathRefused
from services.gateway.deps import ConfigsDep, ObserverDep, StateDep, WriterDep

router = APIRouter(prefix="/config", tags=["config"])

_NOT_FOUND = {404: {"description": "no such service in this build"}}


def _known(configs, service: str) -> None:
    try:
        configs.model(service)
    except UnknownService as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc.args[0])) from None


@router.get("", summary="the current config of every configurable service", response_class=Response,
            responses={200: {"content": {"application/json": {}}}})
async def all_configs(state: StateDep) -> Response:
    # prepared bytes, rebuilt after a config change or an instance coming or going; building may ask
    # a running instance over the bus, so it happens off the event loop
    body = state.config_body
    data = body.get() if body.fresh() else await run_in_threadpool(body.get)
    return Response(data, media_type="application/json", headers={"Cache-Control": "no-store"})


@router.get("/history", summary="accepted configs, newest first")
def history(configs: ConfigsDep, service: Annotated[str | None, Query(max_length=64)] = None,
            limit: Annotated[int, Query(ge=1, le=1000)] = 100) -> dict[str, Any]:
    return {"history": [r.public() for r in configs.store.history(service, limit)]}


@router.get("/{service}", summary="one service's config, its JSON schema and what its instances run",
            responses=_NOT_FOUND)
def one_config(service: str, configs: ConfigsDep, observer: ObserverDep) -> dict[str, Any]:
    _known(configs, service)
    running = {i["instance"]: i["config_revision"] for i in observer.instances() if i["service"] == service and i["up"]}
    return {**configs.current(service), "schema": configs.schema(service), "instances": running}


@router.patch(
    "/{service}",
    summary="JSON merge patch onto the current config; returns once every live instance acknowledged",
    responses={
        401: {"description": "missing or wrong bearer token"},
        404: {"description": "no such service in this build"},
        413: {"description": "request body over the limit (max_body_bytes)"},
        422: {"description": "the merged config is invalid (loc names the field), names a file outside the "
                             "allowed model directories (type path_not_allowed), or a service refused it"},
        429: {"description": "too many failed authentications from this client; see Retry-After"},
        504: {"description": "no (or not every) instance acknowledged in time; nothing changed"},
    },
)
async def patch_config(service: str, _auth: WriterDep, configs: ConfigsDep,
                       patch: Annotated[dict[str, Any], Body(description="RFC 7386 merge patch")]) -> dict[str, Any]:
    _known(configs, service)
    try:
        applied = await run_in_threadpool(configs.apply, service, patch)
    except ValidationError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, validation_details(exc)) from None
    except PathRefused as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, exc.detail()) from None
    except Refused as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            [{"loc": ["body"], "msg": str(exc), "type": "refused_by_service",
                              "instances": exc.errors}]) from None
    except NotAcknowledged as exc:
        raise HTTPException(status.HTTP_504_GATEWAY_TIMEOUT, {"msg": str(exc), "missing": exc.missing}) from None
    return {**applied.record.public(),
            "acks": [{"instance": a.instance, "accepted": a.accepted, "revision": a.revision} for a in applied.acks]}
