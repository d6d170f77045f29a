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
from services.camera.decoded import DecodedFrames, Filler, wanted_arrays
from services.camera.laf import LafDataset, LafError, LafFrame, frame_paths
from services.common.paths import state_dir
from services.stereo.sgm import to_grey

log = logging.getLogger(__name__)

SYNTH_SPLIT = "test"


def frame_header(frame: LafFrame, frame_id: int, stamp_ns: int) -> m.Header:
    return m.Header(source=str(frame.ref.name), frame_id=frame_id, stamp_ns=stamp_ns)


def stereo_message(frame: LafFrame, frame_id: int, stamp_ns: int, right_grey: bool | None = None,
                   ego_mask=None) -> m.StereoFrame:
    """The camera.stereo message of one source frame (what the camera publishes and what the
    offline pipeline replays). The right image goes grey when ``right_grey`` (converted exactly as
    the matchers convert it, services.stereo.sgm.to_grey). ``ego_mask``: the own vehicle's cells
    (services.common.ego). Ground truth never rides along: it is :func:`truth_message` on its own
    stream."""
    right = frame.right
    if right_grey is None:
        right_grey = CameraConfig.model_fields["right_grey"].default
    if right_grey and right.ndim == 3:
        right = to_grey(right, "right")
    return m.StereoFrame(header=frame_header(frame, frame_id, stamp_ns), camera=frame.camera, left=frame.left,
                         right=right, ego_mask=ego_mask)


def truth_message(frame: LafFrame, header: m.Header) -> m.CameraTruth | None:
    """The camera.truth message of a frame, None when the frame has no label and instance images."""
    if frame.labels is None or frame.instances is None:
        return None
    return m.CameraTruth(header=header, labels=frame.labels, instances=frame.instances, disparity=frame.disparity)


def info_message(frame: LafFrame, header: m.Header) -> m.FrameInfo:
    return m.FrameInfo(header=header, camera=frame.camera)


class _Decoded:
    """What both sources share: frames served from the decoded cache (when the config asks for it),
    filled ahead by a background thread; ``decoded_done`` once every frame is in it."""

    def _start_cache(self, dataset: LafDataset, cfg: CameraConfig, more=lambda: False) -> None:
        self.right_grey = cfg.right_grey
        self.decoded: DecodedFrames | None = None
        self.filler: Filler | None = None
        if cfg.frame_cache:
            try:
                self.decoded = DecodedFrames(dataset, Path(cfg.frame_cache_dir) if cfg.frame_cache_dir else None)
            except OSError as exc:  # cannot be made (read-only, or a file in the way): serve the PNGs
                log.warning("no decoded-frame cache (%s); decoding the PNGs of every frame instead", exc)
                return
            # pixels ahead; ground truth only once it is published (then cached like the pixels)
            arrays = wanted_arrays(right_grey=cfg.right_grey, truth=False)
            self.filler = Filler(self.decoded, lambda: list(self.refs), arrays, more)

    @property
    def decoded_done(self) -> bool:
        return self.filler is None or self.filler.done

    def _load(self, dataset: LafDataset, ref, truth: bool) -> LafFrame:
        if self.decoded is not None:
            try:
                return self.decoded.load(ref, right_grey=self.right_grey, truth=truth)
            except OSError as exc:  # a full or read-only disk: serve the PNGs rather than nothing
                log.warning("decoded-frame cache %s unusable (%s); decoding the PNGs of every frame instead",
                            self.decoded.dir, exc)
                self._stop_cache()
                self.decoded = self.filler = None
        frame = dataset.load(ref, ground_truth=truth)
        if self.right_grey:
            frame.right = to_grey(frame.right, "right")
        return frame

    def _stop_cache(self) -> None:
        if self.filler is not None:
            self.filler.close()


class LafSource(_Decoded):
    """Frames of ``DIR`` (split ``test`` unless ``laf:DIR:split``), in file order."""

    def __init__(self, spec: str, cfg: CameraConfig | None = None):
        cfg = cfg or CameraConfig(source=f"laf:{spec}")
        root, _, split = spec.partition(":")
        self.dataset = LafDataset(root, split or "test")
        self.refs = self.dataset.frames()
        if not self.refs:
            raise FileNotFoundError(f"no stereo frames under {root!r} split {split or 'test'!r}")
        self._start_cache(self.dataset, cfg)

    @property
    def done(self) -> bool:
        """Every frame decoded (the bench measures from then on); frames play while they decode."""
        return self.decoded_done

    def available(self) -> int:
        return len(self.refs)

    def load(self, index: int, truth: bool = True) -> LafFrame:
        return self._load(self.dataset, self.refs[index], truth)

    def close(self) -> None:
        self._stop_cache()


class SynthSource(_Decoded):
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
        self.decoded = self.filler = None
        self.right_grey = cfg.right_grey
        self._cfg = cfg

    @property
    def rendered(self) -> bool:
        return len(self.refs) >= self.expected or (self.proc is not None and self.proc.poll() is not None)

    @property
    def done(self) -> bool:
        """Every frame rendered and decoded."""
        return self.rendered and self.filler is not None and self.decoded_done if self._cfg.frame_cache \
            else self.rendered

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
        if self.refs and self.filler is None and self._cfg.frame_cache:
            self._start_cache(self.dataset, self._cfg, more=lambda: not self.rendered)
        return len(self.refs)

    def load(self, index: int, truth: bool = True) -> LafFrame:
        return self._load(self.dataset, self.refs[index], truth)

    def close(self) -> None:
        self._stop_cache()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def open_source(cfg: CameraConfig):
    if cfg.source == "synth":
        return SynthSource(cfg)
    return LafSource(cfg.source[len("laf:"):], cfg)
