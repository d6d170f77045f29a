"""The pipeline bench's figures from hand-made arrivals (no processes, no clock)."""

import pytest

from services.up.bench import summarise

WINDOWS = [(10.0, 12.0), (12.0, 14.0)]
STATUS = {
    "services": {"camera": {"up": True}, "uon": {"up": False, "gave_up": True}},
    "pipeline": {"stages": {"uon": {"messages": 3, "compute_p50_ms": 41.26, "age_p50_ms": 80.04},
                            "fpht": {"messages": 0, "compute_p50_ms": 0.0, "age_p50_ms": 0.0}}},
}


def fused(at, fid, latency_ms, degraded=False, missing=()):
    return (at, fid, int(latency_ms * 1e6), degraded, list(missing))


def test_rates_latencies_and_missing_inputs_count_only_inside_the_windows():
    frames = [fused(9.5, 0, 999.0),  # before the first window: not counted
              fused(10.5, 1, 100.0), fused(11.0, 2, 200.0, degraded=True, missing=["uon"]),
              fused(12.5, 3, 300.0), fused(13.0, 4, 400.0), fused(13.5, 5, 500.0, missing=["uon", "fpht"])]
    camera = [(10.1 + 0.5 * k, k, (512, 1024)) for k in range(8)]
    s = summarise(frames, camera, WINDOWS, STATUS, rate_hz=10.0, window_s=2.0)
    assert s["fused_fps_windows"] == [1.0, 1.5] and s["fused_fps_median"] == 1.25
    assert s["complete_fused_fps_median"] == 1.0  # window 1: one of its two degraded (0.5); window 2: none (1.5)
    assert s["camera_fps_median"] == 2.0
    assert s["fused_frames_measured"] == 5 and s["camera_to_fusion_p50_ms"] == 300.0
    assert s["camera_to_fusion_p95_ms"] == pytest.approx(480.0)
    assert s["degraded_fraction"] == 0.2
    assert s["missing_inputs_count"] == {"uon": 2, "fpht": 1}
    assert s["image_px"] == [1024, 512] and s["repetitions"] == 2
    assert s["stage_compute_p50_ms"] == {"uon": 41.3} and s["stage_age_p50_ms"] == {"uon": 80.0}
    assert s["services_down"] == ["uon"] and s["services_given_up"] == ["uon"]


def test_a_run_without_fused_frames_has_no_latency():
    s = summarise([], [], WINDOWS, {}, rate_hz=10.0, window_s=2.0)
    assert s["fused_fps_median"] == 0.0 and s["camera_to_fusion_p50_ms"] is None
    assert s["degraded_fraction"] is None and s["image_px"] is None


def status(service, stamp_s, cpu_s, dropped=0, pid=7, **extra):
    from proto import messages as m

    return m.Status(service=service, instance="i", host="h", pid=pid, version="v", state="running",
                    stamp_ns=int(stamp_s * 1e9), started_ns=0, frames_in=0, frames_out=0, frames_dropped=dropped,
                    errors={}, latency_p50_ms=0.0, latency_p95_ms=0.0, fps=0.0, config_revision=0,
                    extra={"cpu_s": cpu_s, **extra})


def test_stage_table_turns_each_process_cpu_counter_into_ms_per_camera_frame():
    from services.up.bench import stage_table

    seen = [(9.9, status("stereo", 9.9, 1.0)), (10.9, status("stereo", 10.9, 1.5)),
            (13.9, status("stereo", 13.9, 2.2, dropped=3)),
            (9.95, status("camera", 9.95, 0.0, bytes_out={"camera.stereo": 1})),
            (13.95, status("camera", 13.95, 0.0, bytes_out={"camera.stereo": 30_000_001, "camera.frame": 4000})),
            (9.8, status("uon", 9.8, 5.0)), (13.8, status("uon", 13.8, 6.0)),
            (9.7, status("fpht", 9.7, 0.0, pid=1)), (13.7, status("fpht", 13.7, 9.0, pid=2))]  # restarted
    camera = [(10.0 + 0.4 * k, k, (512, 1024)) for k in range(10)]  # 10 frames in [10, 14)
    drops = [(11.0, "uon", "skipped: newer frame"), (11.5, "uon", "skipped: newer frame"), (20.0, "fpht", "late")]
    t = stage_table(seen, drops, camera, 10.0, 14.0)
    assert t["stages"]["stereo"] == {"cpu_ms_per_camera_frame": 120.0, "cpu_share_of_one_core": 0.3, "frames_dropped": 3,
                                     "outputs_per_camera_frame": 0.0}
    assert t["stages"]["uon"]["cpu_ms_per_camera_frame"] == 100.0
    assert "fpht" not in t["stages"]  # its counter restarted inside the span: no figure rather than a wrong one
    assert t["stages_unmeasured"] == {"fpht": "restarted inside the windows (pid 1 -> 2)"}  # and it says so
    assert t["stage_cpu_ms_per_camera_frame_sum"] == 220.0
    assert t["bus_kb_per_frame"] == {"camera.stereo": 3000.0, "camera.frame": 0.4}  # bytes since the span began
    assert t["bus_mb_per_frame_total"] == 3.0
    assert t["drop_reasons"] == {"uon: skipped: newer frame": 2}


def test_the_bench_is_ready_only_on_a_complete_fused_frame():
    """UpProcess.wait_ready counts fused frames with no stage missing: a degraded one (a stage still
    starting) and an undecodable payload do not open the windows."""
    import threading
    from types import SimpleNamespace

    from proto import messages as m
    from proto.schema import encode
    from services.bench.up_process import UpProcess

    def sample(payload: bytes):
        return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: payload))

    def frame(**kw):
        return encode(m.StixelFrame.from_columns(m.Header("synth", 1, 5), "fusion", 8, {}, **kw))

    up = SimpleNamespace(_lock=threading.Lock(), _fused=[])
    UpProcess._on_fused(up, sample(frame(degraded=True, missing=["fpht"])))
    UpProcess._on_fused(up, sample(b"not msgpack"))
    assert up._fused == []
    UpProcess._on_fused(up, sample(frame()))
    assert len(up._fused) == 1
