"""One code path: the same Lost and Found frames through `lostcargo up --source laf:DIR` over the
bus and through `lostcargo eval` give identical stixels, channel by channel and fused.

The running system is given all the time it needs (slow camera, long waits) so that no frame is
degraded by timing: what is compared is the computation, not the scheduling.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode
from services.common.bus import BusOptions, open_session
from tests.conftest import Processes, wait_for
from tests.system.up import start_up

pytestmark = [pytest.mark.integration, pytest.mark.slow]

FRAMES = 3
WIDTH = 512
# the same channel settings on both paths (processing at the input's width keeps it quick)
SETTINGS = ["stereo.processing_width=512", "stereo.num_disparities=48", "uon.input_width=512"]
CHANNELS = {"uon": "uon.stixels", "fpht": "fpht.stixels", "fusion": "fusion.stixels"}


class StixelTap:
    """Every stixel frame of the three channels seen on the bus, by (source, channel)."""

    def __init__(self, hub: str) -> None:
        self.session = open_session(BusOptions(connect=[hub]))
        self.lock = threading.Lock()
        self.frames: dict[tuple[str, str], m.StixelFrame] = {}
        self.subs = [self.session.declare_subscriber(streams.key("ego", stream), self._on(name))
                     for name, stream in CHANNELS.items()]

    def _on(self, name: str):
        def callback(sample) -> None:
            try:
                f = decode(sample.payload.to_bytes(), m.StixelFrame)
            except ProtoError:
                return
            with self.lock:
                self.frames[(f.header.source, name)] = f
        return callback

    def fused_sources(self) -> set[str]:
        with self.lock:
            return {src for src, name in self.frames if name == "fusion"}

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def laf_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("laf")
    subprocess.run([sys.executable, "-m", "services.cli", "synth", "--out", str(root), "--split", "test",
                    "--frames", str(FRAMES), "--width", str(WIDTH), "--seed", "31", "--workers", "1"],
                   check=True, capture_output=True, timeout=600)
    return root


def bus_stixels(laf_dir, base) -> dict:
    base.mkdir(parents=True, exist_ok=True)
    procs = Processes(base)
    try:
        up_args = ["--source", f"laf:{laf_dir}:test", "--set", "camera.loop=false", "--set", "camera.rate_hz=0.5",
                   "--set", "uon.disparity_wait_ms=5000", "--set", "fusion.deadline_ms=5000"]
        for s in SETTINGS:
            up_args += ["--set", s]
        up = start_up(procs, base / "state", *up_args, timeout=120)
        tap = StixelTap(up.hub)
        try:
            wait_for(lambda: len(tap.fused_sources()) >= FRAMES, timeout=240, interval=0.5,
                     what=f"{FRAMES} fused frames from lostcargo up")
            wait_for(lambda: len(tap.frames) >= FRAMES * len(CHANNELS), timeout=30, interval=0.2,
                     what="the channels' stixel frames")
            with tap.lock:
                return dict(tap.frames)
        finally:
            tap.close()
    finally:
        procs.stop_all()


def eval_stixels(laf_dir, out) -> dict:
    cmd = [sys.executable, "-m", "services.cli", "eval", "--data", str(laf_dir), "--out", str(out / "report"),
           "--no-progress", "--methods", "fpht,uon,fusion-prob", "--stixels-out", str(out / "stixels.jsonl")]
    for s in SETTINGS:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    records = [json.loads(line) for line in (out / "stixels.jsonl").read_text().splitlines()]
    return {(r["source"], name): r[name] for r in records for name in CHANNELS}


def test_bus_and_eval_publish_identical_stixels(laf_dir, tmp_path):
    bus = bus_stixels(laf_dir, tmp_path / "bus")
    offline = eval_stixels(laf_dir, tmp_path)
    assert {src for src, _ in offline} == {src for src, _ in bus} and len(offline) == FRAMES * len(CHANNELS)
    compared = 0
    for key, rec in offline.items():
        live = bus[key]
        assert not live.degraded and not rec["degraded"], key
        rows = live.rows()
        assert len(rows) == len(rec["stixels"]), key
        for a, b in zip(rows, rec["stixels"], strict=True):
            for field, value in a.items():
                other = b[field]
                if isinstance(value, float):  # float32 on the wire, float32 written as a float
                    assert np.float32(value) == np.float32(other) or (np.isinf(value) and np.isinf(other)), \
                        (key, field, value, other)
                else:
                    assert value == other, (key, field, value, other)
        compared += len(rows)
    assert compared > 0, "no stixels at all: the comparison would prove nothing"
