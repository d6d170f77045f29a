"""GET /metrics in the Prometheus text format: per-stage latency histograms, drops, errors."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from services.gateway.deps import ObserverDep, StateDep
from services.gateway.metrics import Exposition

router = APIRouter(tags=["metrics"])


@router.get("/metrics", response_class=PlainTextResponse, summary="Prometheus text exposition")
def metrics(observer: ObserverDep, state: StateDep) -> PlainTextResponse:
    ex = Exposition()
    _gateway_samples(ex, state)
    for stream, hist in observer.age_ms.items():
        ex.histogram("lostcargo_stage_age_ms", "time from capture to the arrival of a stage's output, ms",
                     hist, stream=stream)
    for stream, hist in observer.compute_ms.items():
        ex.histogram("lostcargo_stage_compute_ms", "compute time a stage reports in its output, ms",
                     hist, stream=stream)
    for inst in observer.instances():
        labels = {"service": inst["service"], "instance": inst["instance"]}
        ex.sample("lostcargo_up", "gauge", "1 while the instance holds its token and reports", int(inst["up"]), **labels)
        for field, kind, text in (("frames_in", "counter", "frames handled"),
                                  ("frames_out", "counter", "frames published"),
                                  ("frames_dropped", "counter", "frames skipped or given up")):
            if inst.get(field) is not None:
                ex.sample(f"lostcargo_{field}_total", kind, text, inst[field], **labels)
        for q, field in (("0.5", "latency_p50_ms"), ("0.95", "latency_p95_ms")):
            if inst.get(field) is not None:
                ex.sample("lostcargo_handle_latency_ms", "gauge", "handler latency quantiles a service reports, ms",
                          inst[field], quantile=q, **labels)
        for kind, n in (inst.get("errors") or {}).items():
            ex.sample("lostcargo_errors_total", "counter", "errors by kind", n, kind=kind, **labels)
    for name, s in observer.services().items():
        ex.sample("lostcargo_restarts_total", "counter", "restarts by the supervisor", s["restarts"], service=name)
    pipe = observer.pipeline()
    ex.sample("lostcargo_fused_frames_total", "counter", "fused frames seen by the gateway", pipe["fused_frames"])
    ex.sample("lostcargo_degraded_frames_total", "counter", "fused frames published degraded", pipe["degraded_frames"])
    for stage, reasons in pipe["dropped"].items():
        for reason, n in reasons.items():
            ex.sample("lostcargo_dropped_frames_total", "counter", "frames given up, by stage and reason", n,
                      stage=stage, reason=reason)
    for kind, n in pipe["gateway_errors"].items():
        ex.sample("lostcargo_gateway_errors_total", "counter", "messages the gateway could not read", n, kind=kind)
    return PlainTextResponse(ex.render(), media_type="text/plain; version=0.0.4")


def _gateway_samples(ex: Exposition, state) -> None:
    """What the gateway's own request guard refused, and how its read paths are doing."""
    refused = state.guard_stats.refused
    ex.sample("lostcargo_gateway_auth_failures_total", "counter", "writes refused for a missing or wrong token (401)",
              refused["auth_failed"])
    ex.sample("lostcargo_gateway_auth_throttled_total", "counter",
              "writes refused because the client failed authentication too often (429)", refused["auth_throttled"])
    for reason in ("body_too_large", "connection_cap"):
        ex.sample("lostcargo_gateway_refused_total", "counter", "requests refused by the guard, by reason",
                  refused[reason], reason=reason)
    ex.sample("lostcargo_gateway_requests_in_flight", "gauge", "requests being served now", state.guard_stats.in_flight)
    hub = state.observer.broadcaster
    ex.sample("lostcargo_gateway_stream_viewers", "gauge", "open /stream connections", hub.viewers)
    ex.sample("lostcargo_gateway_stream_skipped_total", "counter", "events slow /stream viewers skipped", hub.skipped)
    for name, body in (("status", state.status_body), ("config", state.config_body)):
        ex.sample("lostcargo_gateway_body_builds_total", "counter", "times a prepared read body was encoded",
                  body.builds, endpoint=name)
