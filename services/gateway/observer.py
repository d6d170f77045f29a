"""What the gateway sees on the bus: instances (liveliness + status), the newest frames, counters.

Every zenoh callback only decodes and updates state under one lock; anything slow (JPEG encoding,
config queries) happens elsewhere. Camera frames (2 MP each) are received only while a page asks
for the preview (``/frames/latest.jpg``) and ``preview_idle_s`` after: a gateway nobody watches
costs the camera nothing. Each update bumps :attr:`BusObserver.version` (what /status
shows) or :attr:`BusObserver.config_epoch` (which instances run which config revision), so the
read endpoints re-encode only after a change. A fused frame is encoded to JSON once, on arrival:
those bytes are /detections/latest and the ``detections`` event of /stream alike. Events
(``status``, ``alive``, ``detections``) go to the one :class:`Broadcaster` of the /stream viewers.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import zenoh

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.codec import decode_obj
from proto.schema import decode, to_obj
from services.common.status import StatusPublisher, percentile, rate_hz
from services.gateway.broadcast import Broadcaster
from services.gateway.metrics import Histogram
from services.gateway.prepared import dumps

log = logging.getLogger(__name__)

# streams whose header age and compute time the gateway measures (the per-stage latencies): the
# stixel streams, a few kB a frame. The disparity and the heat map (megabytes a frame) are not
# received; their handler times are in the stereo and uon processes' own status (latency p50/p95).
STAGE_STREAMS = ("uon.stixels", "fpht.stixels", "fusion.stixels")
SUPERVISOR = "supervisor"
GATEWAY = "gateway"
_MAX_REASONS = 64  # distinct drop reasons kept per stage; later ones are pooled


@dataclass
class InstanceView:
    service: str
    instance: str
    alive: bool = False  # liveliness token present
    status: dict[str, Any] | None = None
    status_at: float | None = None  # monotonic time of the last status
    alive_changed_at: float = field(default_factory=time.monotonic)

    def up(self, now: float, stale_s: float) -> bool:
        if not self.alive:
            return False
        return self.status_at is None or now - self.status_at <= stale_s


@dataclass
class CameraFrame:
    frame_id: int
    stamp_ns: int
    payload: bytes


class BusObserver:
    def __init__(self, session: zenoh.Session, vehicle: str, *, status_stale_s: float = 3.0,
                 forget_down_s: float = 60.0, frame_buffer: int = 8, preview_idle_s: float = 10.0):
        self.session = session
        self.vehicle = vehicle
        self.status_stale_s = status_stale_s
        self.forget_down_s = forget_down_s
        self._status = StatusPublisher(session, vehicle, GATEWAY)
        self.instance = self._status.instance
        self.started_ns = self._status.started_ns
        self.broadcaster = Broadcaster()
        self.version = 0  # bumped by every update /status shows
        self.config_epoch = 0  # bumped when an instance comes, goes or changes config revision
        self._lock = threading.Lock()
        self._instances: dict[tuple[str, str], InstanceView] = {}
        self._frames: collections.deque[CameraFrame] = collections.deque(maxlen=frame_buffer)
        # camera.stereo (2 MP a frame) is subscribed only while a page asks for the preview
        self.preview_idle_s = preview_idle_s
        self._preview_sub: Any = None
        self._preview_asked_at = -1e18
        self._preview_lock = threading.Lock()  # declaring / undeclaring the preview subscriber
        self._frame_arrived = threading.Condition(self._lock)
        self.preview_subscriptions = 0  # how often the preview subscriber was declared
        self.latest_fused: m.StixelFrame | None = None
        self.latest_fused_json: bytes | None = None  # detections_public of latest_fused, encoded on arrival
        self.latest_fused_at: float | None = None
        self.fused_frames = 0
        self.degraded_frames = 0
        self.dropped: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
        self.errors: collections.Counter[str] = collections.Counter()
        self.age_ms = {s: Histogram() for s in STAGE_STREAMS}
        self.compute_ms = {s: Histogram() for s in STAGE_STREAMS}
        self._recent_age: dict[str, collections.deque[float]] = {s: collections.deque(maxlen=256) for s in STAGE_STREAMS}
        self._recent_compute: dict[str, collections.deque[float]] = {s: collections.deque(maxlen=256) for s in STAGE_STREAMS}
        self._fused_times: collections.deque[float] = collections.deque(maxlen=64)
        self._join_callbacks: list[Callable[[str, str], None]] = []
        self._entities: list[Any] = []

    # ---- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        v = self.vehicle
        self._entities += [
            self.session.declare_subscriber(streams.pattern(v, "status"), self._on_status),
            self.session.declare_subscriber(streams.pattern(v, "dropped"), self._on_dropped),
        ]
        for name in STAGE_STREAMS:
            self._entities.append(self.session.declare_subscriber(
                streams.key(v, name), lambda s, _n=name: self._on_stage(_n, s)))
        self._entities.append(self.session.liveliness().declare_subscriber(
            streams.pattern(v, "alive"), self._on_alive, history=True))
        self._entities.append(self.session.liveliness().declare_token(self._status.alive_key))
        self._status.periodic(self._periodic)

    def _periodic(self) -> m.Status:
        self.expire_preview()
        return self.own_status()

    def close(self) -> None:
        self._status.close()
        self._unsubscribe_preview()
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
        self._entities.clear()

    def on_join(self, callback: Callable[[str, str], None]) -> None:
        """``callback(service, instance)`` whenever a liveliness token appears (from a zenoh thread)."""
        self._join_callbacks.append(callback)

    # ---- event fan-out --------------------------------------------------------------------------
    def _emit(self, kind: str, data: bytes) -> None:
        self.broadcaster.publish(kind, data)

    # ---- callbacks (zenoh threads) --------------------------------------------------------------
    def _decode(self, sample: zenoh.Sample, cls: type, what: str):
        try:
            return decode(sample.payload.to_bytes(), cls)
        except ProtoError as exc:
            with self._lock:
                self.errors[f"bad_message.{exc.kind}"] += 1
            log.debug("bad %s message on %s: %s", what, sample.key_expr, exc)
            return None

    def _on_status(self, sample: zenoh.Sample) -> None:
        st = self._decode(sample, m.Status, "status")
        if st is None:
            return
        obj = to_obj(st)
        with self._lock:
            view = self._instances.setdefault((st.service, st.instance), InstanceView(st.service, st.instance))
            if (view.status or {}).get("config_revision") != st.config_revision:
                self.config_epoch += 1
            view.status = obj
            view.status_at = time.monotonic()
            if st.state == "stopping":
                view.alive = False
                self.config_epoch += 1
            self.version += 1
        if self.broadcaster.viewers:
            self._emit("status", dumps(_public_status(obj)))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            parts = streams.parse(self.vehicle, "alive", str(sample.key_expr))
        except ValueError:
            with self._lock:
                self.errors["bad_key"] += 1
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        service, instance = parts["service"], parts["instance"]
        with self._lock:
            view = self._instances.setdefault((service, instance), InstanceView(service, instance))
            view.alive = alive
            view.alive_changed_at = time.monotonic()
            self.version += 1
            self.config_epoch += 1
        if self.broadcaster.viewers:
            self._emit("alive", dumps({"service": service, "instance": instance, "alive": alive}))
        if alive:
            for cb in self._join_callbacks:
                try:
                    cb(service, instance)
                except Exception:  # noqa: BLE001 - a listener bug must not break the bus callback
                    log.exception("join callback failed")

    def _on_dropped(self, sample: zenoh.Sample) -> None:
        d = self._decode(sample, m.FrameDropped, "dropped")
        if d is None:
            return
        with self._lock:
            reasons = self.dropped[d.stage]
            reason = d.reason if d.reason in reasons or len(reasons) < _MAX_REASONS else "other"
            reasons[reason] += 1
            self.version += 1

    def _on_camera(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        # only the header is read now; the image is decoded when someone asks for it
        try:
            header = decode_obj(payload)["header"]
            frame = CameraFrame(int(header["frame_id"]), int(header["stamp_ns"]), payload)
        except (ProtoError, KeyError, TypeError, ValueError):
            with self._lock:
                self.errors["bad_message.camera"] += 1
            return
        with self._lock:
            self._frames.append(frame)
            self._frame_arrived.notify_all()

    def _on_stage(self, name: str, sample: zenoh.Sample) -> None:
        msg = self._decode(sample, streams.stream(name).message, name)
        if msg is None:
            return
        now_ns = time.time_ns()
        age = (now_ns - msg.header.stamp_ns) / 1e6
        compute = float(getattr(msg, "compute_ms", 0.0))
        self.age_ms[name].observe(age)
        self.compute_ms[name].observe(compute)
        body = dumps(detections_public(msg, age_ms=age)) if name == "fusion.stixels" else None
        with self._lock:
            self._recent_age[name].append(age)
            self._recent_compute[name].append(compute)
            self.version += 1
            if body is not None:
                self.latest_fused, self.latest_fused_json = msg, body
                self.latest_fused_at = time.monotonic()
                self._fused_times.append(self.latest_fused_at)
                self.fused_frames += 1
                self.degraded_frames += bool(msg.degraded)
        if body is not None:
            self._emit("detections", body)

    # ---- queries ------------------------------------------------------------------------------
    def instances(self) -> list[dict[str, Any]]:
        """Every instance seen, newest first per service; long-gone ones are forgotten."""
        now = time.monotonic()
        restarts, gave_up = self.supervisor_view()
        out = []
        with self._lock:
            for key, view in list(self._instances.items()):
                up = view.up(now, self.status_stale_s)
                last = max(view.alive_changed_at, view.status_at or 0.0)
                if not up and now - last > self.forget_down_s:
                    del self._instances[key]
                    continue
                out.append(_instance_public(view, up, now, restarts.get(view.service, 0), view.service in gave_up))
        out.sort(key=lambda r: (r["service"], not r["up"], r["instance"]))
        return out

    def services(self) -> dict[str, dict[str, Any]]:
        """Per service: up when any instance is up, how many are, restarts by the supervisor."""
        restarts, gave_up = self.supervisor_view()
        out: dict[str, dict[str, Any]] = {}
        for inst in self.instances():
            s = out.setdefault(inst["service"], {"up": False, "instances_up": 0, "restarts": 0, "gave_up": False})
            s["up"] = s["up"] or inst["up"]
            s["instances_up"] += int(inst["up"])
        # children without a bus presence (the hub router) are up while the supervisor runs them
        for name, child in self.supervisor_children().items():
            if name not in out:
                out[name] = {"up": child.get("state") == "running", "instances_up": 0, "restarts": 0,
                             "gave_up": False, "bus": False}
        for name in gave_up:
            out.setdefault(name, {"up": False, "instances_up": 0, "restarts": 0, "gave_up": True})
        for name, s in out.items():
            s["restarts"] = int(restarts.get(name, 0))
            s["gave_up"] = name in gave_up
        return out

    def supervisor_view(self) -> tuple[dict[str, int], set[str]]:
        """Restarts per service and the services given up, from the newest supervisor status."""
        with self._lock:
            sups = [v for v in self._instances.values() if v.service == SUPERVISOR and v.status]
            if not sups:
                return {}, set()
            newest = max(sups, key=lambda v: v.status_at or 0.0)
            extra = newest.status.get("extra", {}) if newest.status else {}
        restarts = extra.get("restarts", {})
        gave_up = extra.get("gave_up", [])
        return ({str(k): int(v) for k, v in restarts.items()} if isinstance(restarts, dict) else {},
                {str(g) for g in gave_up} if isinstance(gave_up, list) else set())

    def supervisor_children(self) -> dict[str, dict[str, Any]]:
        """Pid and state of every child, as the newest supervisor status says."""
        with self._lock:
            sups = [v for v in self._instances.values() if v.service == SUPERVISOR and v.status and v.alive]
            if not sups:
                return {}
            newest = max(sups, key=lambda v: v.status_at or 0.0)
            children = (newest.status or {}).get("extra", {}).get("children", {})
        return children if isinstance(children, dict) else {}

    def alive_instances(self, service: str) -> list[str]:
        now = time.monotonic()
        with self._lock:
            return sorted(v.instance for v in self._instances.values()
                          if v.service == service and v.up(now, self.status_stale_s))

    # ---- the preview's camera frames, subscribed on demand -------------------------------------------
    def want_preview(self) -> None:
        """A page asked for the preview: keep (or start) the camera.stereo subscription for
        ``preview_idle_s`` more seconds."""
        with self._preview_lock:
            self._preview_asked_at = time.monotonic()
            if self._preview_sub is None:
                self._preview_sub = self.session.declare_subscriber(streams.key(self.vehicle, "camera.stereo"),
                                                                    self._on_camera)
                self.preview_subscriptions += 1

    @property
    def preview_subscribed(self) -> bool:
        return self._preview_sub is not None

    def expire_preview(self, now: float | None = None) -> bool:
        """Drop the camera.stereo subscription (and the buffered frames) when no page asked for the
        preview within ``preview_idle_s``; True when it did."""
        now = time.monotonic() if now is None else now
        return self._unsubscribe_preview(lambda: now - self._preview_asked_at > self.preview_idle_s)

    def _unsubscribe_preview(self, when: Callable[[], bool] = lambda: True) -> bool:
        with self._preview_lock:
            if self._preview_sub is None or not when():
                return False
            sub, self._preview_sub = self._preview_sub, None
        if sub is not None:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
        with self._lock:
            self._frames.clear()  # stale once nobody receives newer ones
        return True

    def preview_frame(self, frame_id: int | None = None, wait_s: float = 1.0) -> CameraFrame | None:
        """The buffered frame ``frame_id`` (else the newest) for the preview; subscribes on demand and
        waits up to ``wait_s`` for a first frame after subscribing."""
        self.want_preview()
        deadline = time.monotonic() + wait_s
        with self._lock:
            while not self._frames:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._frame_arrived.wait(left)
        return self.frame(frame_id)

    def frame(self, frame_id: int | None = None) -> CameraFrame | None:
        """The buffered camera frame ``frame_id``, else the newest one."""
        with self._lock:
            frames = list(self._frames)
        if not frames:
            return None
        if frame_id is not None:
            for f in reversed(frames):
                if f.frame_id == frame_id:
                    return f
        return frames[-1]

    def pipeline(self) -> dict[str, Any]:
        with self._lock:
            fused_age = time.monotonic() - self.latest_fused_at if self.latest_fused_at else None
            times = list(self._fused_times)
            stages = {}
            for s in STAGE_STREAMS:
                ages, comp = np.asarray(self._recent_age[s]), np.asarray(self._recent_compute[s])
                stages[s] = {
                    "messages": len(ages),
                    "age_p50_ms": percentile(ages, 50), "age_p95_ms": percentile(ages, 95),
                    "compute_p50_ms": percentile(comp, 50), "compute_p95_ms": percentile(comp, 95),
                }
            out = {
                "fused_frames": self.fused_frames,
                "degraded_frames": self.degraded_frames,
                "last_frame_id": self.latest_fused.header.frame_id if self.latest_fused else None,
                "last_fused_age_s": fused_age,
                "fused_fps": rate_hz(times),
                "dropped": {stage: dict(r) for stage, r in self.dropped.items()},
                "stages": stages,
                "gateway_errors": dict(self.errors),
            }
        return out

    # ---- the gateway's own status on the bus -------------------------------------------------------
    def own_status(self) -> m.Status:
        with self._lock:
            ages = list(self._recent_age["fusion.stixels"])
            times = list(self._fused_times)
            errors = dict(self.errors)
            fused = self.fused_frames
        return self._status.build(state="running", frames_in=fused, errors=errors, latencies_ms=ages,
                                  fps=rate_hz(times))


_STATUS_FIELDS = ("host", "pid", "version", "state", "frames_in", "frames_out", "frames_dropped", "errors",
                  "latency_p50_ms", "latency_p95_ms", "fps", "config_revision", "started_ns", "stamp_ns")


def _public_status(obj: dict[str, Any]) -> dict[str, Any]:
    return {"service": obj["service"], "instance": obj["instance"], **{k: obj[k] for k in _STATUS_FIELDS}}


def _instance_public(view: InstanceView, up: bool, now: float, restarts: int, gave_up: bool) -> dict[str, Any]:
    st = view.status or {}
    row: dict[str, Any] = {"service": view.service, "instance": view.instance, "up": up, "alive": view.alive,
                           "status_age_s": round(now - view.status_at, 3) if view.status_at else None,
                           "restarts": restarts, "gave_up": gave_up}
    for k in _STATUS_FIELDS:
        row[k] = st.get(k)
    row["errors"] = st.get("errors") or {}
    row["extra"] = st.get("extra") or {}
    return row


def detections_public(frame: m.StixelFrame, age_ms: float | None = None) -> dict[str, Any]:
    """A fused frame as JSON: its identity, how it was made, and one row per stixel."""
    rows = frame.rows()
    for r in rows:
        if not np.isfinite(r["distance_m"]):
            r["distance_m"] = None  # JSON has no infinity; no disparity means no distance
    return {
        "source": frame.header.source, "frame_id": frame.header.frame_id, "stamp_ns": frame.header.stamp_ns,
        "valid": frame.header.valid, "producer": frame.producer, "method": frame.method,
        "degraded": frame.degraded, "missing": list(frame.missing), "stixel_width": frame.stixel_width,
        "compute_ms": frame.compute_ms, "age_ms": age_ms, "count": len(rows), "stixels": rows,
    }
