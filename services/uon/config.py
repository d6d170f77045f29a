"""Configuration of the UON service (appearance channel)."""

from __future__ import annotations

import pathlib

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from services.common import bands

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
FLOAT_MODEL = "models/uon.onnx"  # the trained network (float32)
# its int8 copy, written by `lostcargo quantize` (models/MODEL_CARD.md, Quantisation): the default on the
# CPU (14-20 % less CPU per frame on one thread, style-B pixel AP +0.4 points, the held-out Fusion-Prob
# detection unchanged). The GPU image keeps the float model (docker/Dockerfile.gpu and the compose file's
# uon service set model_path): int8 was measured on the CPU only
INT8_MODEL = "models/uon_int8.onnx"
DEFAULT_MODEL = INT8_MODEL
KNOWN_PROVIDERS = ("CUDAExecutionProvider", "CPUExecutionProvider")
# The paper's rule for UON stixels (§III-A, Algorithm 1): 8 px stixels, a row is obstacle where the
# median of its pixels is, no cut on length, confidence or disparity, no geometric check. The pure function,
# training's validation and the quick evaluation default to it; UonConfig's defaults are the settings
# tuned for the service.
PAPER_STIXELS = {"stixel_width": 8, "obstacle_fraction": 0.5, "min_rows": 1, "min_confidence": 0.0,
                 "verify_min_t": None, "upright_penalty_px2": None}


def resolve_model_path(path: str | pathlib.Path) -> pathlib.Path:
    """An absolute path stays; a relative one is taken from the working directory when it exists
    there, else from the repository / package root (where ``models/uon.onnx`` ships)."""
    p = pathlib.Path(path).expanduser()
    if p.is_absolute() or p.exists():
        return p.resolve()
    return (REPO_ROOT / p).resolve()


def available_providers(wanted: list[str]) -> list[str]:
    """``wanted`` in order, keeping those this onnxruntime build offers (CPU always last resort)."""
    import onnxruntime as ort

    have = set(ort.get_available_providers())
    out = [p for p in wanted if p in have]
    if not out:
        raise ValueError(f"none of the providers {wanted} is available; this onnxruntime offers {sorted(have)}")
    return out


class UonConfig(BaseModel):
    """UON inference and stixel settings. Pixel values are at ``input_width`` unless said otherwise."""

    model_config = ConfigDict(extra="forbid")

    model_path: str = Field(DEFAULT_MODEL, min_length=1,
                            description="ONNX model; relative paths resolve against the working directory, "
                                        "then the repository. Changing it hot-swaps the model after a check")
    providers: list[str] = Field(list(KNOWN_PROVIDERS), min_length=1,
                                 description="onnxruntime execution providers in order of preference; "
                                             "unavailable ones are skipped")
    intra_op_threads: int = Field(1, ge=0, le=64, description="onnxruntime threads inside one operator (0 = default); 1 because on a shared 2-core node more threads oversubscribe the cores (lostcargo bench pipeline: 7.9 vs 3.0 fused frames/s)")
    inter_op_threads: int = Field(1, ge=0, le=64, description="onnxruntime threads across operators (0 = default)")
    input_width: int = Field(1024, ge=64, le=4096,
                             description="width the left image is resized to for the network, px; the heat "
                                         "map is published at this width (HeatMap.input_width says the camera's)")
    stixel_width: int = Field(4, ge=1, le=64, description="stixel width at input_width, px (4: an 8 px stixel cannot be >50 % on an obstacle under 4 px wide)")
    obstacle_fraction: float = Field(0.75, gt=0.0, le=1.0,
                                     description="share of obstacle pixels in a stixel row that makes it obstacle "
                                                 "(0.5 = the paper's median; 0.75 keeps stixels tight on small "
                                                 "obstacles, chosen on held-out training frames, models/MODEL_CARD.md)")
    min_rows: int = Field(1, ge=1, le=256, description="shortest UON stixel kept, rows at input_width")
    min_confidence: float = Field(0.9, ge=0.0, le=1.0,
                                  description="UON stixels whose mean p(obstacle) is lower are dropped "
                                              "(0 = the paper's argmax-only rule). 0.9 chosen with the fusion's "
                                              "p_thresh by the grouped rule on eight held-out sets (python -m "
                                              "services.fusion.working_point; models/MODEL_CARD.md): Fusion-Prob 194 "
                                              "of 301 at 60 false positives (p_thresh 0.05) against 189 at 50 with 0.8 "
                                              "(0.15; at 0.05 its test-palette group made 0.51 per frame) and 194 at "
                                              "62 with 0.85; UON-Stixels alone 47 at 2 false positives against 79 at 11")
    upright_penalty_px2: float | None = Field(
        4.0, ge=0.0, le=1e6,
        description="cut each UON stixel's rows to the part whose disparity stands upright (services/uon/"
                    "upright_rows.py), λ px² of squared row-disparity residual per side cut off; None = the "
                    "network's label runs as they are (the paper). On the eight held-out sets (192 frames, 301 "
                    "instances; stixels from p >= 0.8 then): UON-Stixels 73 found at 14 false positives without, 80 / 14 at λ 1, 79 / 11 at 4, "
                    "77 / 12 at 16; Fusion-Prob 189 / 52 without, 189 / 50 at 4 (models/MODEL_CARD.md)")
    verify_min_t: float | None = Field(
        2.0, description="UON stixels whose box does not fit an upright plane clearly better than the road plane "
                         "on the image intensities (T <= this) are dropped (services/uon/verify.py; None = no "
                         "check). 2 chosen on data/tune2048 and data/valB2048 (models/MODEL_CARD.md)")
    require_disparity: bool = Field(
        True, description="UON stixels whose box holds no valid SGM disparity are dropped when a disparity came: "
                          "they cannot be placed on the road (no distance) and p(D) says nothing of them. Six "
                          "held-out sets: UON false positives 14 -> 8 (yellow hatched paint, sky), Fusion-Prob "
                          "119 / 33 -> 119 / 27, every detection kept (models/MODEL_CARD.md)")
    verify_search_px: float = Field(2.0, gt=0.0, le=16.0, description="α search of the check around the road's "
                                                                      "disparity at the stixel's foot, ± px")
    verify_model_error_px: float = Field(0.1, ge=0.0, le=2.0, description="disparity-model error m of the check's "
                                                                          "residual variance, px (as FPHT's)")
    view: Literal["full", "bands"] = Field("bands", description="full: the whole image at input_width; bands: the "
                                           "far band at the camera's resolution and the near band downsampled "
                                           "(services/common/bands.py), merged on the input grid. bands: "
                                           "Fusion-Prob at <= 0.5 FP per frame 44.8 % vs 41.4 % on data/tune2048 "
                                           "(models/MODEL_CARD.md)")
    split_m: float = Field(bands.SPLIT_M, gt=0.0, le=200.0, description="road distance where the far band ends (bands view), m")
    far_scale: float = Field(bands.FAR_SCALE, gt=0.0, le=1.0, description="far band processing scale (bands view)")
    near_scale: float = Field(bands.NEAR_SCALE, gt=0.0, le=1.0, description="near band processing scale (bands view)")
    temperature: float = Field(1.0, gt=0.0, le=20.0, description="softmax temperature (calibration on held-out "
                                                                 "frames, models/MODEL_CARD.md); 1 = the network's own")
    publish_heatmap: bool = Field(True, description="publish uon.heatmap (fusion needs it)")
    disparity_wait_ms: float = Field(150.0, ge=0.0, le=5000.0,
                                     description="how long a frame waits for its disparity before its stixels "
                                                 "are published without distance, ms")
    cache_frames: int = Field(8, ge=1, le=256, description="frames kept while waiting for the matching input")
    pace: Literal["stereo", "camera"] = Field(
        "stereo", description="stereo: the frames stereo matches (stereo.frame), so that under overload UON, "
                              "stereo and FPHT skip the same frames and the fusion gets whole frames; camera: "
                              "the newest camera frame whenever UON is free. Read when the process starts")

    def resolved_model_path(self) -> pathlib.Path:
        return resolve_model_path(self.model_path)
