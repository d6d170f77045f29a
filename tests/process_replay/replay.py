"""Process replay: each node's step run on a short checked-in recording of camera frames, its
outputs compared with the reference outputs stored beside the recording.

The recording (``frames.mcap``) holds camera.stereo messages as the camera published them; the
steps are those the nodes call (stereo, UON heat map + stixels, FPHT, fusion) with the shipped
default configs, apart from the processing width (the recording is small) and UON's float graph. An intentional change
of what a step computes updates the references with one command:

    .venv/bin/python -m tests.process_replay.replay --update

and the diff of ``reference.npz`` goes into the commit that changed the step. ``--record``
re-renders the frames themselves (rarely needed).
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

import numpy as np

from proto import messages as m
from proto import streams
from proto.schema import encode

HERE = Path(__file__).resolve().parent
RECORDING = HERE / "frames.mcap"
REFERENCE = HERE / "reference.npz"
WIDTH, SEED = 320, 41
# two frames: a crate in the lane, and a low box off-centre beside a taller one farther away
SCENES = ([dict(shape="box", distance_m=10, lateral_m=0.0, width_m=0.6, height_m=0.4, depth_m=0.4)],
          [dict(shape="box", distance_m=8, lateral_m=-1.0, width_m=0.4, height_m=0.2, depth_m=0.3),
           dict(shape="box", distance_m=16, lateral_m=1.0, width_m=0.6, height_m=0.5, depth_m=0.4)])
STIXEL_FIELDS = m.STIXEL_INT_FIELDS + m.STIXEL_FLOAT_FIELDS
# the tolerances a step's output may move by across machines (onnxruntime and OpenCV kernels
# differ in the last bits between CPUs); anything larger is a change of behaviour
TOLERANCE = {"disparity_px": 0.05, "disparity_share": 0.002, "heatmap_dn": 2, "stixel_float_rel": 1e-3}


def steps():
    """The nodes' steps with default configs, processing at the recording's width."""
    from services.fpht.config import FphtConfig
    from services.fpht.step import fpht_step
    from services.fusion.config import FusionConfig
    from services.fusion.pipeline import Pipeline
    from services.stereo.config import StereoConfig
    from services.stereo.step import StereoStep
    from services.uon.config import FLOAT_MODEL, UonConfig
    from services.uon.step import UonStep

    # UON runs its float graph here: onnxruntime's int8 kernels (the CPU default) give results that
    # depend on the CPU's instruction set (between two of our machines a probability moved by 28/255),
    # so an int8 reference would pin the machine it was made on; the float graph should move by rounding only
    return Pipeline(stereo=StereoStep(StereoConfig(processing_width=WIDTH, num_disparities=48)),
                    uon=UonStep(UonConfig(input_width=WIDTH, intra_op_threads=1, model_path=FLOAT_MODEL)),
                    fpht=functools.partial(fpht_step, cfg=FphtConfig()), fusion=FusionConfig())


def outputs(frames) -> dict[str, np.ndarray]:
    """Every step's output per frame, flattened into named arrays (the reference's layout)."""
    pipe = steps()
    out: dict[str, np.ndarray] = {}
    for frame in frames:
        r = pipe.run_frame(frame)
        tag = f"f{frame.header.frame_id}"
        out[f"{tag}/disparity"] = np.asarray(r.disparity.disparity, np.float32)
        out[f"{tag}/heatmap"] = np.asarray(r.heatmap.probs)
        for name, st in r.stixels.items():
            for field in STIXEL_FIELDS:
                out[f"{tag}/{name}/{field}"] = np.asarray(getattr(st, field))
    return out


def differences(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> list[str]:
    """What moved beyond the tolerances, one line per output (empty: the same behaviour)."""
    problems = [f"{k}: missing (the reference has it)" for k in sorted(set(ref) - set(got))]
    problems += [f"{k}: new output (not in the reference)" for k in sorted(set(got) - set(ref))]
    for k in sorted(set(got) & set(ref)):
        a, b = got[k], ref[k]
        if a.shape != b.shape:
            problems.append(f"{k}: shape {a.shape}, reference {b.shape}")
        elif k.endswith("/disparity") and a.ndim == 2:
            moved = np.mean(np.abs(a - b) > TOLERANCE["disparity_px"])
            if moved > TOLERANCE["disparity_share"]:
                problems.append(f"{k}: {100 * moved:.2f} % of pixels moved by > {TOLERANCE['disparity_px']} px")
        elif k.endswith("/heatmap"):
            worst = int(np.abs(a.astype(np.int16) - b.astype(np.int16)).max())
            if worst > TOLERANCE["heatmap_dn"]:
                problems.append(f"{k}: a probability moved by {worst}/255")
        elif np.issubdtype(a.dtype, np.integer):
            if not np.array_equal(a, b):
                problems.append(f"{k}: {a.tolist()} != reference {b.tolist()}")
        elif not np.allclose(a, b, rtol=TOLERANCE["stixel_float_rel"], atol=1e-4, equal_nan=True):
            problems.append(f"{k}: {a.tolist()} != reference {b.tolist()}")
    return problems


def recorded_frames() -> list[m.StereoFrame]:
    from services.record.reader import stereo_frames

    return list(stereo_frames(RECORDING))


def record() -> None:
    """Render the frames and write them as the camera would publish them."""
    from services.camera.synth.render import render
    from services.camera.synth.scene import simple_scene
    from services.common.geometry import LAF_CAMERA_2048
    from services.record.writer import Recorder

    cam = LAF_CAMERA_2048.scaled(WIDTH)
    with Recorder(RECORDING, streams.DEFAULT_VEHICLE, foxglove=False) as rec:
        for i, spec in enumerate(SCENES):
            r = render(simple_scene(obstacles=spec), cam, noise_sigma=1.0, seed=SEED + i)
            frame = m.StereoFrame(header=m.Header("replay", i, 1_000_000_000 * (i + 1)), camera=cam,
                                  left=r.left, right=r.right)
            rec.add("camera.stereo", streams.key(streams.DEFAULT_VEHICLE, "camera.stereo"), encode(frame),
                    frame.header.stamp_ns)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--update", action="store_true", help="write the current outputs as the reference")
    parser.add_argument("--record", action="store_true", help="re-render the recording first")
    args = parser.parse_args(argv)
    if args.record:
        record()
    got = outputs(recorded_frames())
    if args.update or args.record:
        np.savez_compressed(REFERENCE, **got)
        print(f"wrote {REFERENCE} ({len(got)} outputs)")
        return 0
    with np.load(REFERENCE) as ref:
        problems = differences(got, dict(ref))
    print("\n".join(problems) or "same behaviour as the reference")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
