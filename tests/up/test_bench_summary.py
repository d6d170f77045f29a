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
