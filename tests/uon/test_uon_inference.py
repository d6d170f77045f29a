"""onnxruntime inference: shapes, resizing helpers, model validation for hot swap."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from services.uon.config import UonConfig, resolve_model_path  # noqa: E402
from services.uon.export import export_onnx  # noqa: E402
from services.uon.inference import (  # noqa: E402
    ModelLoadError, UonModel, dequantise, load_checked, probs_at, processing_shape, quantise)
from services.uon.nets import build  # noqa: E402

# the hand-made broken models below use torch's TorchScript exporter, which warns that it is legacy
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    torch.manual_seed(0)
    return export_onnx(build("fast", 4).eval(), tmp_path_factory.mktemp("m") / "tiny.onnx")


def test_predict_at_processing_width(tiny_model):
    model = UonModel(tiny_model, ["CPUExecutionProvider"], threads=1)
    img = np.random.default_rng(0).integers(0, 255, (120, 240, 3), dtype=np.uint8)
    p = model.predict(img, input_width=160)
    assert p.shape == (3, 80, 160) and p.dtype == np.float32
    assert np.allclose(p.sum(0), 1, atol=1e-4)
    assert model.predict(img).shape == (3, 120, 240)  # no width: the image's own size


def test_grey_and_16_bit_images_are_accepted(tiny_model):
    model = UonModel(tiny_model, ["CPUExecutionProvider"])
    grey = np.full((32, 64), 40000, dtype=np.uint16)
    assert model.predict(grey).shape == (3, 32, 64)
    with pytest.raises(ValueError, match="uint8 or uint16"):
        model.predict(np.zeros((32, 64, 3), np.float32))


def test_probs_at_resizes_and_keeps_sums():
    p = np.random.default_rng(1).dirichlet([1, 1, 1], size=(10, 20)).transpose(2, 0, 1).astype(np.float32)
    q = probs_at(p, (25, 40))
    assert q.shape == (3, 25, 40)
    assert np.allclose(q.sum(0), 1, atol=1e-5)
    assert probs_at(p, (10, 20)) is p
    with pytest.raises(ValueError, match=r"\(3, H, W\)"):
        probs_at(p[:2], (5, 5))


def test_quantise_round_trip():
    p = np.array([[[0.0, 1.0, 0.5]]] * 3, dtype=np.float32)
    q = quantise(p)
    assert q.dtype == np.uint8 and q[0, 0].tolist() == [0, 255, 128]
    assert np.abs(dequantise(q) - p).max() <= 0.5 / 255 + 1e-7
    r = np.random.default_rng(0).random((3, 64, 96), dtype=np.float32)
    assert np.array_equal(quantise(r), np.rint(r * 255.0).astype(np.uint8))  # nearest, on any grid


def test_processing_shape_keeps_aspect():
    assert processing_shape((1024, 2048), 1024) == (512, 1024)
    assert processing_shape((100, 200), None) == (100, 200)


def test_load_checked_accepts_a_good_model(tiny_model):
    model = load_checked(tiny_model, ["CUDAExecutionProvider", "CPUExecutionProvider"], (1, 1))
    assert "CPUExecutionProvider" in model.providers


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ModelLoadError, match="nope.onnx"):
        load_checked(tmp_path / "nope.onnx")


def test_garbage_file_is_refused(tmp_path):
    bad = tmp_path / "garbage.onnx"
    bad.write_bytes(b"not a model at all")
    with pytest.raises(ModelLoadError, match="garbage.onnx.*cannot be loaded"):
        load_checked(bad)


def _raw_export(module: torch.nn.Module, path) -> None:
    """``module`` as ONNX with the deployed input/output names but none of export_onnx's checks."""
    with torch.no_grad():
        torch.onnx.export(module.eval(), (torch.zeros(1, 3, 32, 64),), str(path), dynamo=False,
                          input_names=["image"], output_names=["probs"],
                          dynamic_axes={"image": {2: "h", 3: "w"}, "probs": {2: "h", 3: "w"}})


def test_model_without_softmax_is_refused(tmp_path):
    path = tmp_path / "logits.onnx"
    _raw_export(build("fast", 4), path)
    with pytest.raises(ModelLoadError, match="not probabilities"):
        load_checked(path)


def test_model_with_wrong_channel_count_is_refused(tmp_path):
    path = tmp_path / "two.onnx"
    _raw_export(torch.nn.Sequential(torch.nn.Conv2d(3, 2, 1), torch.nn.Softmax(1)), path)
    with pytest.raises(ModelLoadError, match="outputs shape"):
        load_checked(path)


def test_no_available_provider_is_named(tiny_model):
    with pytest.raises(ModelLoadError, match="TensorrtExecutionProvider"):
        UonModel(tiny_model, ["TensorrtExecutionProvider"])


def test_config_resolves_relative_paths_against_the_repo(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_model_path("models/uon.onnx").parts[-2:] == ("models", "uon.onnx")
    assert resolve_model_path("models/uon.onnx").is_absolute()
    (tmp_path / "here.onnx").write_bytes(b"x")
    assert resolve_model_path("here.onnx") == tmp_path / "here.onnx"
    with pytest.raises(ValueError):
        UonConfig(stixel_width=0)
    with pytest.raises(ValueError):
        UonConfig(unknown_field=1)
