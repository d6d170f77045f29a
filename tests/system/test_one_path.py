"""One code path: the same Lost and Found frames through `lostcargo up --source laf:DIR` over the
bus and through `lostcargo eval` give identical stixels, channel by channel and fused; and a
recording of that run (`lostcargo record`) evaluated with `lostcargo eval --replay` gives the same
Table I as `lostcargo eval --data`.

The running system is given all the time it needs (slow camera, long waits) so that no frame is
degraded by timing: what is compared is the computation, not the scheduling.
"""

from __future__ import annotations

import json
import signal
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
TABLE_METHODS = ("fpht", "uon", "fusion-and", "fusion-or", "fusion-prob")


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


def bus_stixels(laf_dir, base) -> tuple[dict, object]:
    """The channels' stixel frames of a run of `lostcargo up` on ``laf_dir``, and its recording.

    The camera starts last, as its own process, once the recorder and the services listen, so
    that the recording and the tap see every frame from the first."""
    base.mkdir(parents=True, exist_ok=True)
    procs = Processes(base)
    recording = base / "run.mcap"
    try:
        up_args = ["--no-camera", "--set", "uon.disparity_wait_ms=5000", "--set", "fusion.deadline_ms=5000"]
        for s in SETTINGS:
            up_args += ["--set", s]
        up = start_up(procs, base / "state", *up_args, timeout=120)
        tap = StixelTap(up.hub)
        try:
            wait_for(lambda: all(any(i.get("state") == "running" for i in up.instances(n))
                                 for n in ("stereo", "uon", "fpht", "fusion")), timeout=240, interval=0.5,
                     what="stereo, uon, fpht and fusion running")
            recorder = procs.lostcargo("record", "record", str(recording), "--connect", up.hub, "--no-progress",
                                       "--no-foxglove")
            wait_for(lambda: "recording" in procs.log("record"), timeout=60, interval=0.1, what="the recorder")
            procs.lostcargo("camera", "service", "camera", "--connect", up.hub, "--source", f"laf:{laf_dir}:test",
                            "--rate", "0.5", "--set", "loop=false")
            wait_for(lambda: len(tap.fused_sources()) >= FRAMES, timeout=240, interval=0.5,
                     what=f"{FRAMES} fused frames from lostcargo up")
            wait_for(lambda: len(tap.frames) >= FRAMES * len(CHANNELS), timeout=30, interval=0.2,
                     what="the channels' stixel frames")
            recorder.send_signal(signal.SIGINT)  # the recorder finishes the file's summary and exits
            assert recorder.wait(timeout=60) == 0, procs.log("record")[-3000:]
            with tap.lock:
                return dict(tap.frames), recording
        finally:
            tap.close()
    finally:
        procs.stop_all()


def run_eval(out, *source: str) -> dict:
    """`lostcargo eval` on ``source`` (its flags); returns metrics.json."""
    cmd = [sys.executable, "-m", "services.cli", "eval", *source, "--out", str(out), "--no-progress"]
    for s in SETTINGS:
        cmd += ["--set", s]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text())


def eval_stixels(laf_dir, out) -> tuple[dict, dict]:
    metrics = run_eval(out / "report", "--data", str(laf_dir), "--stixels-out", str(out / "stixels.jsonl"),
                       "--methods", ",".join(TABLE_METHODS))
    records = [json.loads(line) for line in (out / "stixels.jsonl").read_text().splitlines()]
    return {(r["source"], name): r[name] for r in records for name in CHANNELS}, metrics


@pytest.fixture(scope="module")
def both_paths(laf_dir, tmp_path_factory):
    base = tmp_path_factory.mktemp("paths")
    bus, recording = bus_stixels(laf_dir, base / "bus")
    offline, metrics = eval_stixels(laf_dir, base)
    return bus, recording, offline, metrics, base


def test_bus_and_eval_publish_identical_stixels(both_paths):
    bus, _, offline, _, _ = both_paths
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


def test_eval_of_the_recording_prints_the_same_table(both_paths):
    _, recording, _, metrics, base = both_paths
    replayed = run_eval(base / "replayed", "--replay", str(recording), "--methods", ",".join(TABLE_METHODS))
    assert replayed["frames"] == metrics["frames"] == FRAMES and replayed["frames_without_result"] == 0
    assert replayed["objects"] == metrics["objects"] > 0
    for name in TABLE_METHODS:
        a, b = replayed["methods"][name], metrics["methods"][name]
        assert (a["detection_rate"], a["fp_per_frame"], a["frames_with_fp"]) == \
            (b["detection_rate"], b["fp_per_frame"], b["frames_with_fp"]), name
    assert replayed["pixel"]["ap"] == pytest.approx(metrics["pixel"]["ap"], abs=1e-9)
    rows = [line for line in (base / "replayed" / "table.md").read_text().splitlines() if line.startswith("|")]
    assert rows == [line for line in (base / "report" / "table.md").read_text().splitlines() if line.startswith("|")]
