"""The real steps of the in-process pipeline (SGM, UON, FPHT), each built once from its service's
config exactly as the service builds it. Heavy imports (onnxruntime) happen here, when a pipeline
is built.
"""

from __future__ import annotations

import functools


def build_steps(model_path: str | None, *, stereo_cfg=None, uon_cfg=None, fpht_cfg=None,
                threads: int | None = None, providers: list[str] | None = None,
                baselines: bool = True, processing_width: int | None = None) -> dict:
    """Keyword arguments for ``Pipeline(...)``: stereo, uon, fpht, extra."""
    from services.fpht.config import FphtConfig
    from services.fpht.step import fpht_step
    from services.stereo.config import StereoConfig
    from services.stereo.step import StereoStep
    from services.uon.config import UonConfig
    from services.uon.step import UonStep

    stereo_cfg = stereo_cfg or StereoConfig()
    uon_cfg = uon_cfg or UonConfig()
    if processing_width is not None:
        stereo_cfg = StereoConfig.model_validate({**stereo_cfg.model_dump(), "processing_width": processing_width})
        uon_cfg = UonConfig.model_validate({**uon_cfg.model_dump(), "input_width": processing_width})
    if model_path is not None:
        uon_cfg = UonConfig.model_validate({**uon_cfg.model_dump(), "model_path": str(model_path)})
    if threads is not None:
        uon_cfg = UonConfig.model_validate({**uon_cfg.model_dump(), "intra_op_threads": threads})
    if providers is not None:
        uon_cfg = UonConfig.model_validate({**uon_cfg.model_dump(), "providers": providers})
    fpht_cfg = fpht_cfg or FphtConfig()
    return {"stereo": StereoStep(stereo_cfg), "uon": UonStep(uon_cfg),
            "fpht": functools.partial(fpht_step, cfg=fpht_cfg), "extra": _baselines() if baselines else {}}


def _baselines() -> dict:
    """The Stixel baselines (``stixels``, ``semantic-stixels``)."""
    from services.stixels.detector import baseline_methods

    return baseline_methods()
