"""`lostcargo bench pipeline`: the whole system as `lostcargo up` runs it, measured from the outside.

Starts `lostcargo up` (every process plus the gateway, on a private hub and HTTP port, through
:class:`services.bench.up_process.UpProcess`), waits for the first fused frame and a complete camera
source, then listens to every data stream, the status messages and the drop records for
``repeats`` windows of ``window_s`` seconds. Fused frames per second is the median over the windows;
camera-to-fusion latency is the fused frame's arrival time minus its capture stamp (one host, one
clock), percentiles over every frame of all windows.
"""

from __future__ import annotations

import collections
import json
import os
import sys
import threading
import time

import numpy as np
from tqdm import tqdm

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode
from services.bench.up_process import UpProcess
from services.common.bus import BusOptions, open_session
from services.common.runtime import process_threads


# what the bench itself subscribes to: small messages only, so listening costs the system nothing
# noticeable (the bytes every stream carries come from the publishers' own counters, status bytes_out)
CAMERA_STREAM, FUSED_STREAM = "camera.frame", "fusion.stixels"


class _Listener:
    """What the bench hears on the bus: camera frames (their camera.frame announcements), fused
    frames, the processes' own status messages and the drop records (arrival times on the monotonic
    clock)."""

    def __init__(self, hub: str, vehicle: str = streams.DEFAULT_VEHICLE):
        self.session = open_session(BusOptions(connect=[hub], vehicle=vehicle))
        self.lock = threading.Lock()
        self.camera: list[tuple[float, int, tuple[int, int]]] = []
        self.fused: list[tuple[float, int, int, bool, list[str]]] = []  # (at, frame_id, latency_ns, degraded, missing)
        self.status: list[tuple[float, m.Status]] = []
        self.dropped: list[tuple[float, str, str]] = []  # (at, stage, reason)
        self.subs = [self.session.declare_subscriber(streams.key(vehicle, CAMERA_STREAM), self._on_data(CAMERA_STREAM)),
                     self.session.declare_subscriber(streams.key(vehicle, FUSED_STREAM), self._on_data(FUSED_STREAM)),
                     self.session.declare_subscriber(streams.pattern(vehicle, "status"), self._on_status),
                     self.session.declare_subscriber(streams.pattern(vehicle, "dropped"), self._on_dropped)]

    def _on_data(self, name: str):
        def callback(sample) -> None:
            payload = sample.payload.to_bytes()
            at = time.monotonic()
            if name == CAMERA_STREAM:
                self._on_camera(payload, at)
            else:
                self._on_fused(payload, at)
        return callback

    def _on_camera(self, payload: bytes, at: float) -> None:
        try:
            info = decode(payload, m.FrameInfo)
        except ProtoError:
            return
        shape, fid = (info.camera.height, info.camera.width), info.header.frame_id
        with self.lock:
            self.camera.append((at, fid, shape))

    def _on_fused(self, payload: bytes, at: float) -> None:
        now = time.time_ns()
        try:
            f = decode(payload, m.StixelFrame)
        except ProtoError:
            return
        with self.lock:
            self.fused.append((at, f.header.frame_id, now - f.header.stamp_ns, f.degraded, f.missing))

    def _on_status(self, sample) -> None:
        st = self._decoded(sample, m.Status)
        if st is not None:
            with self.lock:
                self.status.append((time.monotonic(), st))

    def _on_dropped(self, sample) -> None:
        d = self._decoded(sample, m.FrameDropped)
        if d is not None:
            with self.lock:
                self.dropped.append((time.monotonic(), d.stage, d.reason))

    @staticmethod
    def _decoded(sample, cls):
        try:
            return decode(sample.payload.to_bytes(), cls)
        except ProtoError:
            return None  # not ours to judge: the services count what they cannot decode

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def _windows(window_s: float, repeats: int) -> list[tuple[float, float]]:
    """``repeats`` measurement windows of ``window_s`` seconds, as (start, end) monotonic times."""
    windows = []
    for _ in tqdm(range(repeats), desc="pipeline windows", unit="window"):
        t0 = time.monotonic()
        time.sleep(window_s)
        windows.append((t0, time.monotonic()))
    return windows


def _newest_before(status: list, t: float) -> dict[str, m.Status]:
    """service → its newest status message that arrived before ``t`` (one instance per service)."""
    out: dict[str, m.Status] = {}
    for at, st in status:
        if at <= t:
            out[st.service] = st
    return out


def stage_table(status: list, dropped: list, camera: list, t0: float, t1: float) -> dict:
    """Per process, over [t0, t1): CPU ms per camera frame (from each process's own CPU counter in
    its status), queue drops and drop records; per stream, the bytes its publishers put on the bus
    per camera frame (their status ``bytes_out`` counters)."""
    first, last = _newest_before(status, t0), _newest_before(status, t1)
    frames = max(sum(1 for c in camera if t0 <= c[0] < t1), 1)
    stages, unmeasured = {}, {}  # every process heard is in one of the two, the latter with why
    per_stream = collections.Counter()
    for name, end in sorted(last.items()):
        start = first.get(name)
        if start is not None and start.pid == end.pid:
            b0, b1 = start.extra.get("bytes_out") or {}, end.extra.get("bytes_out") or {}
            for stream_name, n in b1.items():
                per_stream[stream_name] += n - b0.get(stream_name, 0)
        start = first.get(name)
        if start is None:
            unmeasured[name] = "no status before the first window opened"
            continue
        if start.pid != end.pid:
            unmeasured[name] = f"restarted inside the windows (pid {start.pid} -> {end.pid})"
            continue
        if "cpu_s" not in end.extra or "cpu_s" not in start.extra:
            unmeasured[name] = "its status carries no CPU counter"
            continue
        span_s = max((end.stamp_ns - start.stamp_ns) / 1e9, 1e-9)
        cpu_s = end.extra["cpu_s"] - start.extra["cpu_s"]
        stages[name] = {"cpu_ms_per_camera_frame": round(1e3 * cpu_s / frames, 1),
                        "cpu_share_of_one_core": round(cpu_s / span_s, 3),
                        "frames_dropped": end.frames_dropped - start.frames_dropped,
                        # below 1: the stage skipped frames (newest wins) because it could not keep up
                        "outputs_per_camera_frame": round((end.frames_out - start.frames_out) / frames, 3)}
    reasons = collections.Counter(f"{stage}: {reason}" for at, stage, reason in dropped if t0 <= at < t1)
    for at, st in status:
        if st.service not in last and st.service not in unmeasured:
            unmeasured[st.service] = "first heard after the windows ended"
    return {"stages": stages, "stages_unmeasured": unmeasured,
            "stage_cpu_ms_per_camera_frame_sum": round(sum(v["cpu_ms_per_camera_frame"] for v in stages.values()), 1),
            "bus_kb_per_frame": {k: round(v / frames / 1e3, 1) for k, v in sorted(per_stream.items()) if v},
            "bus_mb_per_frame_total": round(sum(per_stream.values()) / frames / 1e6, 2),
            "drop_reasons": dict(reasons.most_common(12))}


def summarise(fused: list, camera: list, windows: list[tuple[float, float]], status: dict, rate_hz: float,
              window_s: float) -> dict:
    """The figures of a run from what the listener heard inside the windows and the gateway's
    ``/status``: ``fused`` (arrival, frame_id, latency_ns, degraded, missing), ``camera``
    (arrival, frame_id, (h, w)), arrival times on the clock of ``windows``; ``rate_hz`` and
    ``window_s`` as the run was set."""
    fps, complete_fps, cam_fps, lat, degraded = [], [], [], [], 0
    for t0, t1 in windows:
        inside = [f for f in fused if t0 <= f[0] < t1]
        fps.append(len(inside) / (t1 - t0))
        complete_fps.append(sum(1 for f in inside if not f[3]) / (t1 - t0))
        cam_fps.append(sum(1 for c in camera if t0 <= c[0] < t1) / (t1 - t0))
        lat += [f[2] / 1e6 for f in inside]
        degraded += sum(1 for f in inside if f[3])
    missing = collections.Counter(name for t0, t1 in windows for f in fused if t0 <= f[0] < t1 for name in f[4])
    lat_a = np.asarray(lat)
    services = status.get("services", {})
    stages = status.get("pipeline", {}).get("stages", {})
    return {
        "image_px": list(camera[-1][2][::-1]) if camera else None,
        "camera_rate_set_hz": rate_hz,
        "camera_fps_median": round(float(np.median(cam_fps)), 2),
        "fused_fps_median": round(float(np.median(fps)), 2),
        "fused_fps_windows": [round(x, 2) for x in fps],
        "complete_fused_fps_median": round(float(np.median(complete_fps)), 2),  # every input present
        "window_s": window_s,
        "repetitions": len(windows),
        "camera_to_fusion_p50_ms": round(float(np.percentile(lat_a, 50)), 1) if lat_a.size else None,
        "camera_to_fusion_p95_ms": round(float(np.percentile(lat_a, 95)), 1) if lat_a.size else None,
        "camera_to_fusion_p99_ms": round(float(np.percentile(lat_a, 99)), 1) if lat_a.size else None,
        "fused_frames_measured": int(lat_a.size),
        "degraded_fraction": round(degraded / lat_a.size, 3) if lat_a.size else None,
        "missing_inputs_count": dict(missing),
        "stage_compute_p50_ms": {k: round(v["compute_p50_ms"], 1) for k, v in stages.items() if v.get("messages")},
        "stage_age_p50_ms": {k: round(v["age_p50_ms"], 1) for k, v in stages.items() if v.get("messages")},
        "services_down": sorted(n for n, s in services.items() if not s.get("up")),
        "services_given_up": sorted(n for n, s in services.items() if s.get("gave_up")),
    }


def bench_pipeline(window_s: float = 10.0, repeats: int = 3, warmup_s: float = 5.0, width: int = 1024,
                   height: int = 512, rate_hz: float = 10.0, start_timeout_s: float = 900.0,
                   sets: tuple[str, ...] = (), source: str = "synth") -> dict:
    """Sustained fused fps, camera-to-fusion latency and the stages' CPU of the running system.

    ``source`` is the camera's (``synth`` renders ``width``×``height`` scenes into a cache first,
    ``laf:DIR`` replays a folder); ``sets`` are more ``SERVICE.FIELD=JSON`` overrides for
    `lostcargo up` (e.g. another model file).
    """
    with UpProcess(width=width, height=height, rate_hz=rate_hz, sets=sets, start_timeout_s=start_timeout_s,
                   source=source) as up:
        cached = up.wait_ready()
        load_start = [round(x, 2) for x in os.getloadavg()]
        listener = _Listener(up.hub)
        try:
            time.sleep(warmup_s)  # also: every process's status heard before the first window opens
            windows = _windows(window_s, repeats)
            time.sleep(1.5)  # the windows' last frames finish and one more status round arrives
            status = up.get_json("/status")
        finally:
            listener.close()
    with listener.lock:
        fused, camera = list(listener.fused), list(listener.camera)
        table = stage_table(list(listener.status), list(listener.dropped), camera,
                            windows[0][0], windows[-1][1])
    out = summarise(fused, camera, windows, status, rate_hz, window_s)
    cores = os.cpu_count() or 1
    total = table["stage_cpu_ms_per_camera_frame_sum"]
    return {**out, "source": source, "camera_frames_cached": cached, **table,
            "cpu_bound_fps": round(1e3 * cores / total, 2) if total else None, "cores": cores,
            "load_avg_1m": round(os.getloadavg()[0], 2), "load_avg_at_start": load_start,
            "threads_per_process": process_threads(), "target_fused_fps": 15.0 if width >= 2048 else 22.0}


if __name__ == "__main__":
    print(json.dumps(bench_pipeline(sets=tuple(sys.argv[1:])), indent=2))
