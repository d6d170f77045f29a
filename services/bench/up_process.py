"""`lostcargo up` as a measured subject: started on private ports, watched from the bus and over HTTP.

For benches that need the whole running system (the gateway and pipeline benches): a private hub
endpoint, HTTP port and state dir, the camera's source (the synthetic camera with its scene cache
where `lostcargo up` keeps it, or a Lost and Found folder, both with their decoded frames kept
between runs), and a bus listener recording when fused
frames arrive.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

from proto import ProtoError, streams
from proto import messages as m
from proto.schema import decode
from services.common.bus import BusOptions, open_session
from services.common.paths import state_dir

BENCH_TOKEN = "bench-" + "0" * 20


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` so far (its threads included), from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class UpProcess:
    def __init__(self, *, width: int = 1024, height: int = 512, rate_hz: float = 10.0, sets: tuple[str, ...] = (),
                 start_timeout_s: float = 600.0, source: str = "synth"):
        self.hub = f"tcp/127.0.0.1:{free_port()}"
        self.http_port = free_port()
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.start_timeout_s = start_timeout_s
        self.synth_frames = 24
        self.work = Path(tempfile.mkdtemp(prefix="lostcargo-bench-"))
        cache = state_dir() / "synth-cache"  # kept between runs: a second run starts at once
        decoded = state_dir() / "frame-cache"  # the camera's decoded frames, kept between runs too
        self.cmd = [sys.executable, "-m", "services.cli", "--log-level", "WARNING", "up", "--hub", self.hub,
                    "--http", f"127.0.0.1:{self.http_port}", "--state-dir", str(self.work), "--source", source,
                    "--set", f"camera.synth_width={width}", "--set", f"camera.synth_height={height}",
                    "--set", f"camera.rate_hz={rate_hz}", "--set", f"camera.cache_dir={cache}",
                    "--set", f"camera.synth_frames={self.synth_frames}", "--set", f"camera.frame_cache_dir={decoded}"]
        for item in sets:
            self.cmd += ["--set", item]
        self.proc: subprocess.Popen | None = None
        self.session = None
        self._fused: list[float] = []
        self._lock = threading.Lock()
        self._failed = False

    def __enter__(self) -> "UpProcess":
        self._log = open(self.work / "up.log", "wb")
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True,
                                     env={**os.environ, "LOSTCARGO_API_TOKEN": BENCH_TOKEN})
        return self

    def __exit__(self, exc_type, *_exc) -> None:
        self._failed = exc_type is not None
        if self.session is not None:
            self.session.close()
        if self.proc is not None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()
        if not self._failed:  # a failed run keeps its log
            shutil.rmtree(self.work, ignore_errors=True)

    # ---- readiness ------------------------------------------------------------------------------------
    def wait_ready(self) -> int:
        """Until a complete fused frame (no stage missing) arrives on the bus and the camera's source
        has every frame ready (the synthetic renderer finished, every frame decoded), so measurements
        see the system, not the renderer or the PNG decoder; returns the frames the camera holds."""
        deadline = time.monotonic() + self.start_timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"lostcargo up exited with {self.proc.returncode}: "
                                   f"{(self.work / 'up.log').read_text()[-2000:]}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"not ready within {self.start_timeout_s} s; see {self.work / 'up.log'}")
            if self.session is None:
                try:
                    self._listen()
                except Exception:  # noqa: BLE001 - the hub is not up yet
                    time.sleep(0.5)
                    continue
            with self._lock:
                fused = bool(self._fused)
            cached, done = self._camera_cache()
            if fused and done:
                return cached
            time.sleep(0.5)

    def _listen(self) -> None:
        session = open_session(BusOptions(connect=[self.hub]))
        session.declare_subscriber(streams.key(streams.DEFAULT_VEHICLE, "fusion.stixels"), self._on_fused)
        self.session = session

    def _on_fused(self, sample) -> None:
        # only a complete fused frame says that every stage runs: a stage still starting (numba
        # compiling its kernels into a fresh cache) leaves the fusion degraded meanwhile
        try:
            frame = decode(sample.payload.to_bytes(), m.StixelFrame)
        except ProtoError:
            return
        if frame.degraded or frame.missing:
            return
        with self._lock:
            self._fused.append(time.monotonic())

    def _camera_cache(self) -> tuple[int, bool]:
        """(frames the camera holds, whether its source is complete) from its status in /status."""
        try:
            inst = [i for i in self.get_json("/status")["instances"] if i["service"] == "camera" and i["up"]]
        except OSError:
            return 0, False
        extras = [i.get("extra") or {} for i in inst]
        return (max((int(e.get("cached_frames", 0)) for e in extras), default=0),
                any(bool(e.get("source_done")) for e in extras))

    # ---- measurements -------------------------------------------------------------------------------
    def fused_rate(self, window_s: float, start: float | None = None) -> float:
        """Fused frames per second arriving on the bus in ``[start, start + window_s)`` (monotonic)."""
        start = time.monotonic() if start is None else start
        time.sleep(max(0.0, start + window_s - time.monotonic()))
        with self._lock:
            n = sum(1 for t in self._fused if start <= t < start + window_s)
        return n / window_s

    def get_json(self, path: str) -> dict:
        with urllib.request.urlopen(self.url + path, timeout=5) as r:
            return json.loads(r.read())

    def pid_of(self, service: str) -> int:
        pids = [i["pid"] for i in self.get_json("/status")["instances"] if i["service"] == service and i["up"]]
        if not pids:
            raise RuntimeError(f"no running {service} instance in /status")
        return int(pids[0])

    def metric(self, name: str) -> dict[str, float]:
        """Samples of one metric family from /metrics, by their label text."""
        with urllib.request.urlopen(self.url + "/metrics", timeout=5) as r:
            text = r.read().decode()
        out = {}
        for line in text.splitlines():
            if line.startswith(name) and not line.startswith("#"):
                key, _, value = line.rpartition(" ")
                out[key[len(name):] or "value"] = float(value)
        return out
