"""The whole running system: `lostcargo up` with the synthetic source, every service a real process.

One `up` serves the module (starting it costs most of the time); the tests run in file order and
the destructive one (kill -9) is last. The images are 512×256 and the camera runs at 2 Hz so the
2-core machine keeps up; fusion's deadline is generous for the same reason (timings are the
bench's business, not the tests').
"""

from __future__ import annotations

import collections
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.codec import decode_obj
from proto.schema import decode
from services.common.bus import BusOptions, open_session
from services.fusion.config import FusionConfig
from tests.conftest import Processes, wait_for
from tests.system.up import start_up

pytestmark = pytest.mark.integration

SERVICES = ("camera", "stereo", "uon", "fpht", "fusion")
# shared across runs: rendering the synthetic scenes is the slowest part of starting up
SYNTH_CACHE = Path(tempfile.gettempdir()) / "lostcargo-test-synth-cache"
UP_ARGS = ["--set", "camera.synth_width=512", "--set", "camera.synth_height=256", "--set", "camera.synth_frames=8",
           "--set", f"camera.cache_dir={SYNTH_CACHE}", "--set", "camera.rate_hz=2",
           "--set", "fusion.deadline_ms=3000"]


# another UON model file for these tests (e.g. one being trained)
MODEL_ENV = "LOSTCARGO_TEST_UON_MODEL"
if os.environ.get(MODEL_ENV):
    UP_ARGS += ["--set", f"uon.model_path={os.environ[MODEL_ENV]}"]


class Tap:
    """The test's own view of the bus: camera headers, fused frames and drop records, with arrival times."""

    def __init__(self, hub: str):
        self.session = open_session(BusOptions(connect=[hub]))
        self.lock = threading.Lock()
        self.camera: dict[int, float] = {}
        self.fused: list[tuple[float, m.StixelFrame]] = []
        self.dropped: dict[int, list[tuple[str, str]]] = collections.defaultdict(list)
        v = "ego"
        self.subs = [
            self.session.declare_subscriber(streams.key(v, "camera.stereo"), self._on_camera),
            self.session.declare_subscriber(streams.key(v, "fusion.stixels"), self._on_fused),
            self.session.declare_subscriber(streams.pattern(v, "dropped"), self._on_dropped),
        ]

    def _on_camera(self, sample):
        try:  # the header only: the images stay untouched views
            fid = int(decode_obj(sample.payload.to_bytes())["header"]["frame_id"])
        except (ProtoError, KeyError, TypeError, ValueError):
            return  # garbage injected by a test
        with self.lock:
            self.camera.setdefault(fid, time.monotonic())

    def _on_fused(self, sample):
        try:
            f = decode(sample.payload.to_bytes(), m.StixelFrame)
        except ProtoError:
            return
        with self.lock:
            self.fused.append((time.monotonic(), f))

    def _on_dropped(self, sample):
        try:
            d = decode(sample.payload.to_bytes(), m.FrameDropped)
        except ProtoError:
            return
        with self.lock:
            self.dropped[d.header.frame_id].append((d.stage, d.reason))

    def fused_after(self, t: float) -> list[m.StixelFrame]:
        with self.lock:
            return [f for at, f in self.fused if at >= t]

    def close(self):
        for s in self.subs:
            s.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    SYNTH_CACHE.mkdir(exist_ok=True)
    base = tmp_path_factory.mktemp("system")
    procs = Processes(base)
    try:
        up = start_up(procs, base / "state", *UP_ARGS, timeout=120)
        tap = Tap(up.hub)
        try:
            # synthetic frames are rendered ahead on first use and the UON model loads: allow for it
            wait_for(lambda: up.get("/readyz").status_code == 200, timeout=240, interval=0.5,
                     what=f"/readyz 200; last: {up.get('/readyz').text}")
            yield up, tap, procs
        finally:
            tap.close()
    finally:
        procs.stop_all()


def _restarts(up) -> dict[str, int]:
    return {n: s["restarts"] for n, s in up.status()["services"].items()}


def test_fused_stixels_for_consecutive_frames_and_every_frame_accounted_for(system):
    up, tap, _ = system
    t0 = time.monotonic()

    def first_ten() -> list[int]:
        with tap.lock:
            ids = sorted(fid for fid, at in tap.camera.items() if at >= t0)
        return ids[:10] if len(ids) >= 10 else []

    # a window of ten camera frames, however long the loaded machine takes to send them
    window = wait_for(first_ten, timeout=120, interval=0.1, what="ten camera frames")

    def unaccounted() -> list[int]:
        with tap.lock:
            return [fid for fid in window if not any(f.header.frame_id == fid for _, f in tap.fused)
                    and not tap.dropped.get(fid)]

    # every frame of the window ends fused or dropped (fusion's deadline is 3 s)
    wait_for(lambda: not unaccounted(), timeout=30, interval=0.1,
             what="every frame of the window fused or dropped with a reason")
    with tap.lock:
        fused = {f.header.frame_id: f for _, f in tap.fused}
        dropped = {fid: list(v) for fid, v in tap.dropped.items()}
    assert all(reason for fid in window for _, reason in dropped.get(fid, []))

    ids = sorted(fid for fid in window if fid in fused)
    steps = [b - a for a, b in zip(ids[:-1], ids[1:], strict=True)]
    assert steps.count(1) >= 3, f"fused frame ids of the window: {ids}"
    with tap.lock:
        published = [f.header.frame_id for _, f in tap.fused]
    assert len(published) == len(set(published)), "a frame was fused twice"
    for fid in ids:
        f = fused[fid]
        assert f.producer == "fusion" and f.method == "prob"
        assert np.all((f.confidence >= 0.0) & (f.confidence <= 1.0))
        finite = f.disparity > 0
        assert np.all(np.isfinite(f.distance_m[finite])) and np.all(f.distance_m[finite] > 0)
        if f.degraded:
            assert f.missing, f"degraded frame {fid} names no missing input"


def test_config_patch_is_acknowledged_and_changes_the_next_outputs(system):
    up, tap, _ = system
    assert up.patch("/config/fusion", {"p_thresh": 0.9}, auth=False).status_code == 401
    bad = up.patch("/config/fusion", {"p_thresh": 1.5})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "p_thresh"]
    assert up.get("/config/fusion").json()["config"]["p_thresh"] == FusionConfig().p_thresh

    r = up.patch("/config/fusion", {"p_thresh": 0.0})
    assert r.status_code == 200, r.text
    assert r.json()["acked_by"] == [i["instance"] for i in up.instances("fusion")]
    after0 = time.monotonic() + 0.5
    wait_for(lambda: sum(len(f) for f in tap.fused_after(after0)) >= 5 and len(tap.fused_after(after0)) >= 4,
             timeout=60, what="stixels with p_thresh 0")
    low = [c for f in tap.fused_after(after0) for c in f.confidence if c < 0.9]
    assert low, "every candidate scored >= 0.9, the threshold change below could not show"

    r = up.patch("/config/fusion", {"p_thresh": 0.9})
    assert r.status_code == 200, r.text
    after9 = time.monotonic() + 0.5
    wait_for(lambda: len(tap.fused_after(after9)) >= 4, timeout=60, what="frames after p_thresh 0.9")
    assert all(np.all(f.confidence >= 0.9) for f in tap.fused_after(after9))
    wait_for(lambda: all(i["config_revision"] == r.json()["revision"] for i in up.instances("fusion")),
             timeout=5, what="fusion status reports the new revision")

    # back to a middle threshold for the live view
    assert up.patch("/config/fusion", {"p_thresh": 0.5}).status_code == 200


def test_under_overload_frames_are_skipped_once_at_stereo_and_fused_frames_are_whole(system):
    """With the camera far faster than two cores can match, stereo skips frames at its input (with
    the reason) and hands the ones it takes to UON and FPHT: these skip none of their own, and the
    fused frames have every input."""
    up, tap, _ = system
    assert up.patch("/config/camera", {"rate_hz": 100.0}).status_code == 200
    try:
        t0 = time.monotonic() + 1.0
        wait_for(lambda: len(tap.fused_after(t0)) >= 12, timeout=90, interval=0.2, what="fused frames at 100 Hz")
        t1 = time.monotonic()
        window = [f for f in tap.fused_after(t0)]
        with tap.lock:
            sent = [fid for fid, at in tap.camera.items() if t0 <= at < t1]
            drops = [(stage, reason) for fid in sent for stage, reason in tap.dropped.get(fid, [])]
    finally:
        assert up.patch("/config/camera", {"rate_hz": 2.0}).status_code == 200
    stereo_skips = [r for stage, r in drops if stage == "stereo"]
    assert len(sent) > len(window) and stereo_skips, (len(sent), len(window), drops[:5])
    assert all("in flight downstream" in r or "newer message arrived on camera.stereo" in r for r in stereo_skips), set(stereo_skips)
    assert not [d for d in drops if d[0] in ("uon", "fpht")], drops
    complete = [f for f in window if not f.degraded]
    assert len(complete) >= 0.9 * len(window), [f.missing for f in window if f.degraded]


def test_garbage_on_every_input_key(system):
    up, tap, _ = system
    before = _restarts(up)
    errors_before = {i["service"]: sum((i["errors"] or {}).values()) for i in up.status()["instances"] if i["up"]}
    keys = [streams.key("ego", name) for name, s in streams.STREAMS.items()
            if s.message is not None and not s.parts]
    rng = np.random.default_rng(11)
    session = tap.session
    deadline = time.monotonic() + 4.0
    while time.monotonic() < deadline:
        for k in keys:
            session.put(k, bytes(rng.integers(0, 256, int(rng.integers(0, 2000)), dtype=np.uint8)))
        time.sleep(0.02)
    resumed = time.monotonic()
    wait_for(lambda: len(tap.fused_after(resumed)) >= 4, timeout=60, what="real fused frames after the garbage")
    status = up.status()
    assert _restarts(up) == before and not any(s["gave_up"] for s in status["services"].values())
    assert all(status["services"][s]["up"] for s in SERVICES)
    errors_after = {i["service"]: sum((i["errors"] or {}).values()) for i in status["instances"] if i["up"]}
    for service in ("stereo", "uon", "fpht", "fusion", "gateway"):
        assert errors_after.get(service, 0) > errors_before.get(service, 0), (service, errors_after)


def test_live_view_in_chromium(system, tmp_path):
    from tests.gateway.browser import chromium_driver, close_driver

    up, _, _ = system
    driver = chromium_driver()
    try:
        driver.get(up.url + "/")
        state = lambda: driver.execute_script("return window.lostcargo")  # noqa: E731
        wait_for(lambda: state()["framesDrawn"] > 0 and state()["stixelsDrawn"] > 0, timeout=60,
                 what="a frame drawn with stixels")
        wait_for(lambda: set(SERVICES) | {"gateway", "supervisor"} <= set(state().get("services") or []),
                 timeout=10, what="every service in the status table")
        w, h = driver.execute_script("const c = document.getElementById('canvas'); return [c.width, c.height]")
        assert (w, h) == (512, 256)
        drawn = state()["framesDrawn"]  # a few more frames and status rows for the picture
        wait_for(lambda: state()["framesDrawn"] >= drawn + 3, timeout=30, what="three more frames drawn")
        shot = tmp_path / "liveview.png"
        driver.save_screenshot(str(shot))
        target = os.environ.get("LOSTCARGO_SCREENSHOT")  # e.g. docs/images/liveview.png for the README
        if target:
            Path(target).write_bytes(shot.read_bytes())
    finally:
        close_driver(driver)


def _lacks_fpht(f: m.StixelFrame) -> bool:
    return any(name.startswith("fpht") for name in f.missing)


def test_kill_fpht_degrades_then_recovers_and_gateway_restart_keeps_config(system):
    up, tap, procs = system
    assert up.patch("/config/fusion", {"p_thresh": 0.55}).status_code == 200  # what the new gateway must serve
    (fpht,) = up.instances("fpht")
    restarts = _restarts(up)
    os.kill(fpht["pid"], signal.SIGKILL)
    killed = time.monotonic()
    wait_for(lambda: not up.status()["services"]["fpht"]["up"], timeout=2.0, interval=0.05, what="fpht down")
    assert time.monotonic() - killed < 2.0

    wait_for(lambda: any(f.degraded and _lacks_fpht(f) for f in tap.fused_after(killed)), timeout=30,
             what="degraded frames naming fpht")
    wait_for(lambda: up.status()["services"]["fpht"]["restarts"] == restarts.get("fpht", 0) + 1
             and up.status()["services"]["fpht"]["up"], timeout=60, what="fpht restarted by the supervisor")
    back = time.monotonic()
    wait_for(lambda: any(not _lacks_fpht(f) for f in tap.fused_after(back)), timeout=90,
             what="fused frames with fpht again")

    (gw,) = up.instances("gateway")
    os.kill(gw["pid"], signal.SIGKILL)

    def restarted_with_config() -> bool:
        try:
            cfg = up.get("/config/fusion").json()
        except Exception:  # noqa: BLE001 - refused while it restarts
            return False
        return cfg.get("config", {}).get("p_thresh") == 0.55 and cfg.get("source") == "stored"

    wait_for(restarted_with_config, timeout=60, interval=0.3, what="restarted gateway with the last accepted config")
    wait_for(lambda: up.get("/readyz").status_code == 200, timeout=30, what="ready again")
    assert procs.procs[0][1].poll() is None, "lostcargo up itself must keep running"
