"""`lostcargo bench gateway`: HTTP load on the gateway beside the running pipeline, loopback only.

Starts `lostcargo up` on the synthetic camera (private hub, HTTP port and state dir, like
`lostcargo bench pipeline`), waits for fused frames and a full scene cache, then alternates windows
of ``duration_s``: the pipeline's fused rate alone, and the same with ``clients`` concurrent HTTP
clients reading ``/status`` and ``/detections/latest``. Each client keeps one
keep-alive connection and sends its next request ``think_s`` after the previous answer (a dashboard
polling; ``think_s=0`` is a closed loop as fast as answers come). The load runs in its own process
with a minimal asyncio HTTP/1.1 client at niceness 10 so that the load generator's CPU stays small
beside what it measures; its own CPU time and the gateway's are reported with the figures.

Bounded by construction: the target is always the 127.0.0.1 port this bench opened, at most
``MAX_CLIENTS`` clients for at most ``MAX_DURATION_S`` seconds.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import subprocess
import sys
import time

import numpy as np

from services.bench.up_process import UpProcess, process_cpu_s

MAX_CLIENTS = 1000
MAX_DURATION_S = 120.0
PATHS = ("/status", "/detections/latest")
LOAD_NICE = 10


def bench_gateway(clients: int = 100, duration_s: float = 20.0, think_s: float = 0.5, repeats: int = 3,
                  warmup_s: float = 5.0, width: int = 1024, height: int = 512, rate_hz: float = 10.0) -> dict:
    """``repeats`` pairs of windows (pipeline alone, pipeline with the load) and a last one alone;
    the machine's other work drifts, so the rates are medians over the windows of each kind."""
    if not 1 <= clients <= MAX_CLIENTS or not 0 < duration_s <= MAX_DURATION_S or not 1 <= repeats <= 10:
        raise ValueError(f"clients must be 1..{MAX_CLIENTS}, duration_s in (0, {MAX_DURATION_S}], repeats 1..10")
    quiet, loaded, cpu_quiet, cpu_loaded, loads, runs = [], [], [], [], [], []
    with UpProcess(width=width, height=height, rate_hz=rate_hz) as up:
        up.wait_ready()
        time.sleep(warmup_s)
        pid = up.pid_of("gateway")
        for i in range(2 * repeats + 1):
            cpu0 = process_cpu_s(pid)
            loads.append(os.getloadavg()[0])
            if i % 2 == 0:
                quiet.append(up.fused_rate(duration_s))
                cpu_quiet.append((process_cpu_s(pid) - cpu0) / duration_s)
                continue
            fps, run = _loaded_window(up, clients, duration_s, think_s)
            loaded.append(fps)
            runs.append(run)
            cpu_loaded.append((process_cpu_s(pid) - cpu0) / duration_s)
        builds = up.metric("lostcargo_gateway_body_builds_total")
    without, during = float(np.median(quiet)), float(np.median(loaded))
    return {
        **_pooled(runs),
        "fused_fps_without_load": round(without, 2),
        "fused_fps_with_load": round(during, 2),
        "fused_ratio_with_load": round(during / without, 3) if without else None,
        "fused_fps_windows_without": [round(x, 2) for x in quiet],
        "fused_fps_windows_with": [round(x, 2) for x in loaded],
        # shares of one core; "without" is the gateway following the bus with no HTTP client
        "gateway_cpu_share_without_load": round(float(np.median(cpu_quiet)), 3),
        "gateway_cpu_share_with_load": round(float(np.median(cpu_loaded)), 3),
        "load_process_cpu_share": round(sum(r["load_process_cpu_s"] for r in runs) / (repeats * duration_s), 3),
        "status_body_builds_total": builds.get('{endpoint="status"}'),
        "load_avg_1m_per_window": [round(x, 2) for x in loads],
        "camera_rate_set_hz": rate_hz,
        "image_px": [width, height],
        "target": {"errors": 0, "p95_ms_max": 50.0, "fused_ratio_min": 0.9},
    }


def _loaded_window(up: UpProcess, clients: int, duration_s: float, think_s: float) -> tuple[float, dict]:
    """Fused rate while the load process runs, and what the load process measured (latencies kept)."""
    t0 = time.monotonic()
    load = subprocess.Popen([sys.executable, "-m", "services.bench.gateway", "--port", str(up.http_port),
                             "--clients", str(clients), "--duration", str(duration_s), "--think", str(think_s),
                             "--latencies"], stdout=subprocess.PIPE)
    # the window opens once the load process is up and every client has sent its first request
    fps = up.fused_rate(duration_s - 2.0, start=t0 + 1.5)
    out, _ = load.communicate(timeout=duration_s + 60)
    if load.returncode != 0:
        raise RuntimeError(f"the load process exited with {load.returncode}")
    return fps, json.loads(out)


def _pooled(runs: list[dict]) -> dict:
    """Request figures over every loaded window together."""
    lat = np.concatenate([np.asarray(r.pop("latencies_ms")) for r in runs])
    errors: dict[str, int] = {}
    for r in runs:
        for k, n in r["errors_by_kind"].items():
            errors[k] = errors.get(k, 0) + n
    first = runs[0]
    return {
        "clients": first["clients"], "think_s": first["think_s"], "paths": first["paths"],
        "loaded_windows": len(runs), "window_s": first["duration_s"],
        "requests": int(lat.size), "requests_per_s": round(float(np.median([r["requests_per_s"] for r in runs])), 1),
        "errors": sum(errors.values()), "errors_by_kind": errors,
        **_latency_figures(lat),
    }


def _latency_figures(a: np.ndarray) -> dict:
    if not a.size:
        return {"p50_ms": None, "p95_ms": None, "max_ms": None}
    return {"p50_ms": round(float(np.percentile(a, 50)), 2), "p95_ms": round(float(np.percentile(a, 95)), 2),
            "max_ms": round(float(a.max()), 2)}


# ---- the load process ---------------------------------------------------------------------------
async def _one_client(port: int, stop_at: float, think_s: float, lat_ms: list[float], errors: dict[str, int]) -> None:
    loop = asyncio.get_running_loop()
    await asyncio.sleep(random.uniform(0, max(think_s, 0.05)))  # spread the first requests
    reader = writer = None
    i = random.randrange(len(PATHS))
    while loop.time() < stop_at:
        path = PATHS[i % len(PATHS)]
        i += 1
        try:
            if writer is None:
                reader, writer = await asyncio.open_connection("127.0.0.1", port)
            t0 = time.perf_counter()
            writer.write(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
            status, close = await asyncio.wait_for(_read_response(reader), 10.0)
            lat_ms.append((time.perf_counter() - t0) * 1e3)
            if status != 200:
                errors[f"http_{status}"] = errors.get(f"http_{status}", 0) + 1
            if close:
                writer.close()
                writer = None
        except (OSError, asyncio.TimeoutError, asyncio.IncompleteReadError, ValueError) as exc:
            errors[type(exc).__name__] = errors.get(type(exc).__name__, 0) + 1
            if writer is not None:
                writer.close()
            writer = None
        if think_s:
            await asyncio.sleep(think_s)
    if writer is not None:
        writer.close()


async def _read_response(reader: asyncio.StreamReader) -> tuple[int, bool]:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split(" ", 2)[1])
    fields = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:] if ln)}
    await reader.readexactly(int(fields.get("content-length", "0")))
    return status, fields.get("connection", "").lower() == "close"


async def _load(port: int, clients: int, duration_s: float, think_s: float, keep: bool = False) -> dict:
    lat: list[float] = []
    errors: dict[str, int] = {}
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await asyncio.gather(*(_one_client(port, t0 + duration_s, think_s, lat, errors) for _ in range(clients)))
    wall = loop.time() - t0
    a = np.asarray(lat)
    return {
        "clients": clients, "think_s": think_s, "duration_s": duration_s, "paths": list(PATHS),
        "requests": int(a.size), "requests_per_s": round(a.size / wall, 1),
        "errors": sum(errors.values()), "errors_by_kind": errors,
        **_latency_figures(a),
        **({"latencies_ms": [round(x, 3) for x in lat]} if keep else {}),
    }


def _load_main() -> int:
    parser = argparse.ArgumentParser(description="HTTP load on a local gateway (used by `lostcargo bench gateway`)")
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--clients", type=int, default=100)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--think", type=float, default=0.5)
    parser.add_argument("--latencies", action="store_true", help="include every latency in the JSON")
    args = parser.parse_args()
    if not 1 <= args.clients <= MAX_CLIENTS or not 0 < args.duration <= MAX_DURATION_S:
        parser.error(f"--clients 1..{MAX_CLIENTS}, --duration (0, {MAX_DURATION_S}]")
    # the clients stand in for other machines: like the gateway, they yield the CPU to the pipeline
    # (their own waits then count in the latencies they report, which makes those pessimistic)
    os.nice(LOAD_NICE)
    try:
        import uvloop

        uvloop.install()
    except ImportError:
        pass
    result = asyncio.run(_load(args.port, args.clients, args.duration, args.think, args.latencies))
    times = os.times()
    result["load_process_cpu_s"] = round(times.user + times.system, 2)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(_load_main())
