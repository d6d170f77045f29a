"""`bus` bench section: codec cost and process-to-process hop over zenoh for 1024×512 stereo frames."""

from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import threading
import time

import numpy as np

from proto import messages as m
from proto import streams
from proto.schema import decode, encode
from services.bench.bus_peer import stereo_frame
from services.common.bus import BusOptions, open_session

VEHICLE = "bench"


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _wait_port(endpoint: str, timeout: float = 15.0) -> None:
    host, port = endpoint.split("/")[1].split(":")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            socket.create_connection((host, int(port)), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"router on {endpoint} did not come up")


def codec_figures(reps: int = 30) -> dict:
    frame = stereo_frame(0)
    enc, dec = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        payload = encode(frame)
        t1 = time.perf_counter()
        decode(payload, m.StereoFrame)
        t2 = time.perf_counter()
        enc.append((t1 - t0) * 1e3)
        dec.append((t2 - t1) * 1e3)
    return {
        "payload_mb": round(len(payload) / 1e6, 3),
        "encode_p50_ms": round(statistics.median(enc), 3),
        "decode_p50_ms": round(statistics.median(dec), 3),
        "encode_decode_p50_ms": round(statistics.median([a + b for a, b in zip(enc, dec)]), 3),
        "codec_repetitions": reps,
    }


def hop_figures(connect_to: str, listen_here: str | None = None, frames_paced: int = 60, frames_flood: int = 100,
                sender_prefix: list[str] | None = None) -> dict:
    """Receive from a sender process: latency (paced) and throughput (flood).

    ``sender_prefix`` runs the sender under a wrapper (e.g. ``ip netns exec NS``) for the network bench.
    """
    opts = BusOptions(connect=[connect_to], listen=[listen_here] if listen_here else ["tcp/127.0.0.1:0"], vehicle=VEHICLE)
    session = open_session(opts)
    lat_ms: list[float] = []
    arrivals: list[tuple[float, int]] = []
    lock = threading.Lock()

    def on_frame(sample):
        payload = sample.payload.to_bytes()
        f = decode(payload, m.StereoFrame)
        now = time.time_ns()
        with lock:
            lat_ms.append((now - f.header.stamp_ns) / 1e6)
            arrivals.append((time.perf_counter(), len(payload)))

    sub = session.declare_subscriber(streams.key(VEHICLE, "camera.stereo"), on_frame)
    try:
        def send(n: int, paced: float) -> None:
            cmd = [*(sender_prefix or []), sys.executable, "-m", "services.bench.bus_peer", "--connect", connect_to,
                   "--vehicle", VEHICLE, "--frames", str(n), "--paced", str(paced)]
            subprocess.run(cmd, check=True, timeout=120, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

        send(frames_paced, 20.0)
        time.sleep(0.3)
        with lock:
            paced_lat = lat_ms[5:] if len(lat_ms) > 10 else list(lat_ms)  # first frames include route setup
            received_paced = len(lat_ms)
            lat_ms.clear()
            arrivals.clear()
        send(frames_flood, 0.0)
        time.sleep(0.3)
        with lock:
            flood = list(arrivals)
    finally:
        sub.undeclare()
        session.close()
    span = flood[-1][0] - flood[0][0] if len(flood) > 1 else float("nan")
    mb = sum(n for _, n in flood[1:]) / 1e6
    return {
        "hop_p50_ms": round(float(np.percentile(paced_lat, 50)), 3),
        "hop_p95_ms": round(float(np.percentile(paced_lat, 95)), 3),
        "hop_frames": len(paced_lat),
        "paced_frames_received": received_paced,
        "paced_frames_sent": frames_paced,
        "throughput_mb_s": round(mb / span, 1) if span == span and span > 0 else None,
        "throughput_frames_s": round((len(flood) - 1) / span, 1) if span == span and span > 0 else None,
        "flood_frames_received": len(flood),
        "flood_frames_sent": frames_flood,
    }


def bench_bus() -> dict:
    out = codec_figures()
    endpoint = _free_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "services.cli", "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_port(endpoint)
        out.update(hop_figures(endpoint))
    finally:
        router.terminate()
        router.wait(timeout=10)
    return out
