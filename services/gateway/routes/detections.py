"""Fused stixels of the newest frame, the camera image behind them, and a live event stream."""

from __future__ import annotations

import time
from typing import Annotated, AsyncIterator

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.responses import Response, StreamingResponse

from services.gateway.deps import ObserverDep
from services.gateway.imaging import left_jpeg

router = APIRouter(tags=["detections"])

_KEEPALIVE_S = 10.0


@router.get("/detections/latest", summary="fused stixels of the newest frame with distances and confidences",
            response_class=Response,
            responses={200: {"content": {"application/json": {}}}, 404: {"description": "no fused frame has arrived yet"}})
async def latest_detections(observer: ObserverDep) -> Response:
    # encoded once when the frame arrived; ``age_ms`` is its age on arrival at the gateway
    body = observer.latest_fused_json
    if body is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "no fused frame has arrived yet")
    return Response(body, media_type="application/json", headers={"Cache-Control": "no-store"})


@router.get("/frames/latest.jpg", summary="left image of a recent camera frame as JPEG",
            response_class=Response,
            responses={200: {"content": {"image/jpeg": {}}}, 404: {"description": "no camera frame yet"}})
def latest_frame(observer: ObserverDep,
                 frame_id: Annotated[int | None, Query(ge=0, description="this frame if still buffered")] = None,
                 quality: Annotated[int, Query(ge=10, le=95)] = 80) -> Response:
    frame = observer.preview_frame(frame_id)
    if frame is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "no camera frame has arrived yet")
    try:
        fid, width, height, jpeg = left_jpeg(frame.payload, quality)
    except Exception as exc:  # noqa: BLE001 - a frame that passed the header check may still be bad
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"camera frame {frame.frame_id} cannot be shown: {exc}") from None
    return Response(jpeg, media_type="image/jpeg", headers={
        "X-Frame-Id": str(fid), "X-Image-Width": str(width), "X-Image-Height": str(height),
        "Cache-Control": "no-store"})


@router.get("/stream", summary="server-sent events: detections, status and liveliness as they happen",
            response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}})
async def stream(request: Request, observer: ObserverDep,
                 max_events: Annotated[int | None, Query(ge=1, le=100_000, description="close after this many")] = None,
                 max_s: Annotated[float | None, Query(gt=0, le=86_400, description="close after this long")] = None,
                 ) -> StreamingResponse:
    hub = observer.broadcaster
    deadline = time.monotonic() + max_s if max_s else None

    async def events() -> AsyncIterator[bytes]:
        cursor, sent = hub.join(), 0
        try:
            yield b": lostcargo event stream\n\n"
            while max_events is None or sent < max_events:
                frames, cursor = hub.since(cursor)
                if frames:
                    frames = frames[: max_events - sent] if max_events is not None else frames
                    sent += len(frames)
                    yield b"".join(frames)
                    continue
                timeout = _KEEPALIVE_S if deadline is None else min(_KEEPALIVE_S, deadline - time.monotonic())
                if timeout <= 0:
                    return
                if not await hub.wait(timeout):
                    if await request.is_disconnected():
                        return
                    if deadline is None or deadline > time.monotonic():
                        yield b": keepalive\n\n"
        finally:
            hub.leave()

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})
