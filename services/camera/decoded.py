"""Decoded frames: each frame of a Lost and Found folder decoded once into raw ``.npy`` arrays,
memory-mapped afterwards.

A real camera driver hands over raw pixels; decoding 2 MP PNGs (about 350 ms of CPU per frame at
2048×1024 with ground truth) would make the camera process measure the file format instead. So the
camera decodes every array a frame needs once, into ``<cache>/<folder key>/<scene>/<stem>.<array>.npy``,
and from then on a frame is a memory map: publishing it costs the copy into the message.

The camera's filler thread decodes the pixels (``left``, ``right`` or ``right_grey``) of every frame
ahead; the ground truth is decoded on first use only (when it is published), so nothing is decoded
that nobody reads. An entry is checked against the source
files' size and modification time once per process; a changed source is decoded again, and the
cache of a folder that no longer exists is removed when a camera next opens a source.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import threading
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from services.camera.laf import FrameRef, LafDataset, LafFrame, frame_paths
from services.common.paths import state_dir
from services.stereo.sgm import to_grey

log = logging.getLogger(__name__)

PIXELS = ("left", "right", "right_grey")
TRUTH = ("labels", "instances", "disparity")
_SOURCES = ("left", "left16", "right", "right16", "disparity", "labels", "instances", "camera")


_ORIGIN = "origin.txt"  # the source folder a cache folder was made from


def prune(base: Path) -> list[Path]:
    """Remove the cache folders under ``base`` whose source folder no longer exists (a temporary
    folder long gone, say); returns what was removed."""
    gone = []
    for entry in base.glob(f"*/{_ORIGIN}") if base.is_dir() else ():
        try:
            origin = Path(entry.read_text().strip())
        except OSError:
            continue
        if not origin.exists():
            shutil.rmtree(entry.parent, ignore_errors=True)
            gone.append(entry.parent)
    return gone


def default_root() -> Path:
    return state_dir() / "frame-cache"


def wanted_arrays(*, right_grey: bool, truth: bool) -> tuple[str, ...]:
    return ("left", "right_grey" if right_grey else "right") + (TRUTH if truth else ())


class DecodedFrames:
    """Frames of ``dataset`` served from the decoded cache under ``root`` (decoding what is missing)."""

    def __init__(self, dataset: LafDataset, root: Path | None = None):
        self.dataset = dataset
        base = Path(root) if root else default_root()
        ident = f"{dataset.root.resolve()}:{dataset.split}"
        self.dir = base / f"{dataset.root.name}-{dataset.split}-{hashlib.sha1(ident.encode()).hexdigest()[:12]}"
        self._checked: set[FrameRef] = set()
        self._cameras: dict[FrameRef, object] = {}
        prune(base)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / _ORIGIN).write_text(str(dataset.root.resolve()))
        self._lock = threading.Lock()  # the filler thread and the camera loop decode the same way

    # ---- files ----------------------------------------------------------------------------------
    def _file(self, ref: FrameRef, array: str) -> Path:
        return self.dir / ref.scene / f"{ref.stem}.{array}.npy"

    def _stamp_file(self, ref: FrameRef) -> Path:
        return self.dir / ref.scene / f"{ref.stem}.source.json"

    def _source_stamp(self, ref: FrameRef) -> dict[str, list[int]]:
        out = {}
        for key, path in frame_paths(self.dataset.root, self.dataset.split, ref).items():
            if key in _SOURCES and path.exists():
                st = path.stat()
                out[key] = [st.st_size, st.st_mtime_ns]
        return out

    def _check(self, ref: FrameRef) -> None:
        """Once per process: drop the entry of ``ref`` when its source files changed."""
        if ref in self._checked:
            return
        stamp = self._source_stamp(ref)
        path = self._stamp_file(ref)
        try:
            same = json.loads(path.read_text()) == stamp
        except (OSError, ValueError):
            same = False
        if not same:
            for name in PIXELS + TRUTH + ("camera",):
                self._file(ref, name).unlink(missing_ok=True)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(json.dumps(stamp))
            os.replace(tmp, path)
        self._checked.add(ref)

    def _save(self, ref: FrameRef, array: str, value: np.ndarray) -> None:
        path = self._file(ref, array)
        tmp = path.with_name(path.name + ".tmp.npy")
        np.save(tmp, np.ascontiguousarray(value))
        os.replace(tmp, path)  # a reader sees the whole array or none

    def complete(self, ref: FrameRef, arrays: Iterable[str]) -> bool:
        with self._lock:
            self._check(ref)
            return all(self._file(ref, a).exists() or self._absent(ref, a) for a in arrays)

    def _absent(self, ref: FrameRef, array: str) -> bool:
        """The folder has no such truth for this frame (recorded as an empty marker)."""
        return self._file(ref, array).with_suffix(".none").exists()

    # ---- decoding ---------------------------------------------------------------------------------
    def _decode(self, ref: FrameRef, arrays: tuple[str, ...]) -> None:
        """Decode the PNGs of ``ref`` and write every array of ``arrays`` not cached yet."""
        missing = [a for a in arrays if not self._file(ref, a).exists() and not self._absent(ref, a)]
        if not missing:
            return
        frame = self.dataset.load(ref, ground_truth=any(a in TRUTH for a in missing))
        for a in missing:
            if a == "right_grey":
                value = to_grey(frame.right, "right")
            else:
                value = getattr(frame, a)
            if value is None:
                self._file(ref, a).with_suffix(".none").touch()
            else:
                self._save(ref, a, value)

    def load(self, ref: FrameRef, *, right_grey: bool, truth: bool) -> LafFrame:
        """The frame with ``left``, the right image (grey (H, W) when ``right_grey``) and, when
        ``truth``, labels / instances / disparity, all memory maps of the cache."""
        arrays = wanted_arrays(right_grey=right_grey, truth=truth)
        with self._lock:
            self._check(ref)
            self._decode(ref, arrays)
        got = {a: None if self._absent(ref, a) else np.load(self._file(ref, a), mmap_mode="r") for a in arrays}
        camera = self._cameras.get(ref)
        if camera is None:
            camera = self._cameras[ref] = self.dataset.camera(ref, *got["left"].shape[1::-1])
        right = got.pop("right_grey", None) if right_grey else got.pop("right")
        return LafFrame(ref=ref, left=got["left"], right=right, camera=camera, disparity=got.get("disparity"),
                        labels=got.get("labels"), instances=got.get("instances"))

    def fill(self, refs: Callable[[], list[FrameRef]], arrays: tuple[str, ...], stop: threading.Event,
             more: Callable[[], bool] = lambda: False, poll_s: float = 0.5) -> None:
        """Decode ``arrays`` of every frame of ``refs()`` ahead; with ``more()`` true, wait for more frames."""
        while not stop.is_set():
            pending = [r for r in refs() if not self.complete(r, arrays)]
            for ref in pending:
                if stop.is_set():
                    return
                with self._lock:
                    self._decode(ref, arrays)
            if not pending and not more():
                return
            if not pending:
                stop.wait(poll_s)


class Filler:
    """A background thread running :meth:`DecodedFrames.fill`; ``done`` once every frame is cached."""

    def __init__(self, frames: DecodedFrames, refs: Callable[[], list[FrameRef]], arrays: tuple[str, ...],
                 more: Callable[[], bool] = lambda: False):
        self.frames, self.arrays = frames, arrays
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(refs, more), name="decode-ahead", daemon=True)
        self._thread.start()

    def _run(self, refs, more) -> None:
        try:
            self.frames.fill(refs, self.arrays, self._stop, more)
        except BaseException as exc:  # noqa: BLE001 - reported through the camera's source state
            self.error = exc
            log.warning("decoding frames ahead failed: %s", exc)

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


__all__ = ["DecodedFrames", "Filler", "wanted_arrays", "default_root"]
