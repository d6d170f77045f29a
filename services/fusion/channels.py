"""The real channels of the in-process pipeline: SGM, UON (network + stixels) and FPHT, each built
once from its service's config and wrapped in the call shapes :class:`services.fusion.pipeline.Pipeline`
expects. Heavy imports (onnxruntime) happen here, when a pipeline is built.
"""

from __future__ import annotations

import importlib.util
import logging


log = logging.getLogger(__name__)


def build_channels(model_path: str | None, *, stereo_cfg=None, uon_cfg=None, fpht_cfg=None,
                   threads: int | None = None, providers: list[str] | None = None,
                   baselines: bool = True, processing_width: int | None = None) -> dict:
    """Keyword arguments for ``Pipeline(...)``: stereo, uon, uon_stixels, fpht, extra."""
    from services.fpht.config import FphtConfig
    from services.fpht.detector import detect as fpht_detect
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import compute_disparity, make_matcher
    from services.uon.config import UonConfig
    from services.uon.inference import UonModel
    from services.uon.pipeline import stixels_on_grid

    stereo_cfg = stereo_cfg or StereoConfig()
    uon_cfg = uon_cfg or UonConfig()
    if processing_width is not None:
        stereo_cfg = StereoConfig.model_validate({**stereo_cfg.model_dump(), "processing_width": processing_width})
        uon_cfg = UonConfig.model_validate({**uon_cfg.model_dump(), "input_width": processing_width})
    fpht_cfg = fpht_cfg or FphtConfig()
    matcher = make_matcher(stereo_cfg)

    def stereo(left, right, camera):
        return compute_disparity(left, right, camera, stereo_cfg, matcher)

    path = model_path or str(uon_cfg.resolved_model_path())
    intra = threads if threads is not None else uon_cfg.intra_op_threads
    model = UonModel(path, providers=providers or uon_cfg.providers, threads=(intra, uon_cfg.inter_op_threads),
                     input_width=uon_cfg.input_width)

    def uon(left):
        return model.predict(left)

    def stixels_uon(probs, disparity, camera):
        return stixels_on_grid(probs, disparity, camera, uon_cfg)

    def fpht(left, right, disparity, camera):
        return fpht_detect(left, right, disparity, camera, fpht_cfg)

    extra = _baselines() if baselines else {}
    return {"stereo": stereo, "uon": uon, "uon_stixels": stixels_uon, "fpht": fpht, "extra": extra}


def _baselines() -> dict:
    """The Stixel baselines (``stixels``, ``semantic-stixels``) where this build has them."""
    if importlib.util.find_spec("services.stixels.detector") is None:
        return {}
    try:
        from services.stixels.detector import baseline_methods  # type: ignore[attr-defined]
    except ImportError as exc:
        log.warning("stixel baselines not usable: %s", exc)
        return {}
    return baseline_methods()
