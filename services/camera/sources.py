"""Frame sources of the camera service: a Lost and Found folder, or synthetic scenes rendered ahead.

A source yields :class:`LafFrame` objects (see ``services.camera.laf``) in a fixed order. The synthetic
source renders into a cache folder in the Lost and Found layout with a background ``lostcargo synth``
process and serves the frames already complete, so the live rate never waits for the renderer once
the first frame exists, and a restart finds the cache filled.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

from proto import messages as m
from services.camera.config import CameraConfig
from services.camera.laf import LafDataset, LafError, LafFrame, frame_paths
from services.common.paths import state_dir

log = logging.getLogger(__name__)

SYNTH_SPLIT = "test"


def stereo_message(frame: LafFrame, frame_id: int, stamp_ns: int, ground_truth: bool = True) -> m.StereoFrame:
    """The camera.stereo message of one source frame (what the camera publishes and what the
    offline pipeline replays); ground truth rides along when asked for and the frame has it."""
    gt = None
    if ground_truth and frame.labels is not None and frame.instances is not None:
        gt = m.GroundTruth(labels=frame.labels, instances=frame.instances, disparity=frame.disparity)
    header = m.Header(source=str(frame.ref.name), frame_id=frame_id, stamp_ns=stamp_ns)
    return m.StereoFrame(header=header, camera=frame.camera, left=frame.left, right=frame.right, ground_truth=gt)


class LafSource:
    """Frames of ``DIR`` (split ``test`` unless ``laf:DIR:split``), in file order."""

    def __init__(self, spec: str):
        root, _, split = spec.partition(":")
        self.dataset = LafDataset(root, split or "test")
        self.refs = self.dataset.frames()
        if not self.refs:
            raise FileNotFoundError(f"no stereo frames under {root!r} split {split or 'test'!r}")
        self.done = True

    def available(self) -> int:
        return len(self.refs)

    def load(self, index: int) -> LafFrame:
        return self.dataset.load(self.refs[index])


class SynthSource:
    """Synthetic scenes rendered ahead by a ``lostcargo synth`` child process into a cache."""

    def __init__(self, cfg: CameraConfig):
        base = Path(cfg.cache_dir) if cfg.cache_dir else state_dir() / "synth-cache"
        self.root = base / f"{cfg.synth_width}x{cfg.synth_height}-seed{cfg.synth_seed}-n{cfg.synth_frames}"
        self.expected = cfg.synth_frames
        self.dataset: LafDataset | None = None  # the folder may not exist before the first frame
        self.refs = self._complete()
        self.proc: subprocess.Popen | None = None
        if len(self.refs) < self.expected:
            self.root.mkdir(parents=True, exist_ok=True)
            cmd = [sys.executable, "-m", "services.cli", "synth", "--out", str(self.root), "--split", SYNTH_SPLIT,
                   "--frames", str(cfg.synth_frames), "--seed", str(cfg.synth_seed),
                   "--width", str(cfg.synth_width), "--height", str(cfg.synth_height),
                   "--workers", str(cfg.synth_workers)]
            log.info("rendering %d synthetic frames ahead into %s", cfg.synth_frames, self.root)
            self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(self.root / "synth.log", "ab"))

    @property
    def done(self) -> bool:
        return len(self.refs) >= self.expected or (self.proc is not None and self.proc.poll() is not None)

    def _complete(self) -> list:
        if self.dataset is None:
            try:
                self.dataset = LafDataset(self.root, SYNTH_SPLIT)
            except LafError:
                return []
        # write_frame writes the objects JSON last: its presence marks a complete frame
        return [r for r in self.dataset.frames() if frame_paths(self.root, SYNTH_SPLIT, r)["objects"].exists()]

    def available(self) -> int:
        if len(self.refs) < self.expected:
            self.refs = self._complete()
            if self.proc is not None and self.proc.poll() not in (None, 0):
                raise RuntimeError(f"synthetic renderer exited with {self.proc.returncode}; see {self.root / 'synth.log'}")
        return len(self.refs)

    def load(self, index: int) -> LafFrame:
        return self.dataset.load(self.refs[index])

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def open_source(cfg: CameraConfig):
    if cfg.source == "synth":
        return SynthSource(cfg)
    return LafSource(cfg.source[len("laf:"):])
