"""Int8 quantisation (services/uon/quantize.py) and the shipped int8 model against the float one."""

import pathlib

import numpy as np
import onnx
import pytest

from services.camera.laf import FrameRef, write_frame
from services.common.geometry import LAF_CAMERA_2048
from services.uon.config import FLOAT_MODEL, INT8_MODEL, UonConfig, resolve_model_path
from services.uon.inference import file_sha256, load_checked
from services.uon.labels import BACKGROUND, FREE, OBSTACLE
from services.uon.quantize import calibration_inputs, quantize

# wider than UonConfig's input_width, so that the bands view runs (narrower inputs take the full view)
W, H = 2048, 1024
CAM = LAF_CAMERA_2048.scaled(W)


def _frame(seed: int) -> np.ndarray:
    """A grey road below a black sky with a red block: the colour oracle's three classes."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W, 3), np.uint8)
    img[H // 2:] = 100
    v, u = rng.integers(H * 70 // 128, H * 110 // 128), rng.integers(0, W - 160)
    img[v:v + 80, u:u + 128] = (255, 0, 0)
    return img


@pytest.fixture(scope="module")
def train_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("calib")
    for k in range(3):
        img = _frame(k)
        write_frame(root, "train", FrameRef("calib", 0, k), left=img, right=img, camera=CAM,
                    disparity=np.full((H, W), 4.0, np.float32))
    return root


def _ops(path) -> set[str]:
    return {n.op_type for n in onnx.load(str(path)).graph.node}


def test_calibration_inputs_are_the_service_views(train_folder, oracle_model):
    inputs = calibration_inputs(oracle_model, str(train_folder), "train", frames=2)
    # per frame: the full view at input_width, then the bands view's near and far band
    assert len(inputs) == 2 * 3
    w = UonConfig().input_width
    assert inputs[0].shape == (1, 3, w * H // W, w) and inputs[0].dtype == np.float32
    assert inputs[1].shape[1] == 3 and inputs[1].shape[3] < W  # near band at half resolution


def test_calibration_refuses_the_test_split(train_folder, oracle_model):
    with pytest.raises(ValueError, match="test split"):
        calibration_inputs(oracle_model, str(train_folder), "test")


def test_static_quantisation_keeps_the_oracle_classes(tmp_path, train_folder, oracle_model):
    out = tmp_path / "oracle_int8.onnx"
    info = quantize(oracle_model, out, str(train_folder), "train", frames=3)  # the shipped recipe
    assert info["calibration_inputs"] == 3 and info["method"] == "percentile"
    assert {"QuantizeLinear", "DequantizeLinear"} <= _ops(out)
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert {"quantisation", "quantised_from", "classes"} <= set(meta)
    assert meta["quantised_from_sha256"] == file_sha256(oracle_model)
    f = load_checked(oracle_model, ["CPUExecutionProvider"], (1, 1))
    q = load_checked(out, ["CPUExecutionProvider"], (1, 1))
    img = _frame(7).transpose(2, 0, 1)[None].astype(np.float32)
    pf, pq = f.run(img)[0], q.run(img)[0]
    assert (pq.argmax(0) == pf.argmax(0)).all()
    assert set(np.unique(pq.argmax(0))) == {FREE, OBSTACLE, BACKGROUND}
    assert np.abs(pq - pf).max() < 0.05


def test_qoperator_and_dynamic_formats(tmp_path, train_folder, oracle_model):
    qop = quantize(oracle_model, tmp_path / "qop.onnx", str(train_folder), frames=1, fmt="qoperator",
                   per_channel=True, method="minmax", views=("full", "bands"))
    assert qop["calibration_inputs"] == 3
    assert "QLinearConv" in _ops(qop["out"])
    dyn = quantize(oracle_model, tmp_path / "dyn.onnx", dynamic=True)
    assert "calibration_inputs" not in dyn and "ConvInteger" in _ops(dyn["out"])
    for path in (qop["out"], dyn["out"]):
        load_checked(path, ["CPUExecutionProvider"], (1, 1))


def test_static_quantisation_needs_calibration_frames(tmp_path, train_folder, oracle_model):
    with pytest.raises(ValueError, match="calibration frames"):
        quantize(oracle_model, tmp_path / "x.onnx")
    with pytest.raises(ValueError, match="one size"):
        quantize(oracle_model, tmp_path / "x.onnx", str(train_folder), views=("full", "bands"))


@pytest.mark.slow
def test_shipped_int8_model_is_close_to_the_float_model_on_a_rendered_frame():
    from services.camera.synth.render import render
    from services.camera.synth.scene import simple_scene
    from services.uon.labels import classes_from_labels
    from services.uon.pipeline import heatmap_probs, run_uon

    cfg = UonConfig()
    int8_path = resolve_model_path(INT8_MODEL)
    if not int8_path.exists():
        pytest.fail(f"the int8 model {int8_path} is missing (make it: models/MODEL_CARD.md, Quantisation)")
    q = load_checked(int8_path, ["CPUExecutionProvider"], (1, 1), cfg.input_width)
    f = load_checked(resolve_model_path(FLOAT_MODEL), ["CPUExecutionProvider"], (1, 1), cfg.input_width)
    assert q.metadata["arch"] == f.metadata["arch"] and "QuantizeLinear" in _ops(int8_path)
    cam = LAF_CAMERA_2048.scaled(1024)
    box = dict(shape="box", distance_m=15.0, lateral_m=0.3, width_m=0.3, height_m=0.3, depth_m=0.3,
               color=(0.6, 0.45, 0.25))
    r = render(simple_scene(obstacles=[box], seed=3), cam, noise_sigma=1.0, seed=3)
    on_box = classes_from_labels(r.labels) == OBSTACLE
    # the bands view runs only on inputs wider than input_width: at 512 the near band is half this frame
    for view, width in (("full", cfg.input_width), ("bands", 512)):
        c = cfg.model_copy(update={"view": view, "input_width": width})
        pf, pq = heatmap_probs(f, r.left, r.camera, c), heatmap_probs(q, r.left, r.camera, c)
        d = np.abs(pq - pf)
        # measured (full / bands): mean 0.0020 / 0.0009, 99th percentile 0.038 / 0.022, argmax agreement
        # 99.8 / 99.9 %
        assert d.mean() < 0.01 and np.percentile(d, 99) < 0.1, view
        assert (pq.argmax(0) == pf.argmax(0)).mean() > 0.99, view
    res = run_uon(q, r.left, r.camera, cfg, r.disparity)
    hit = [on_box[v0:v1 + 1, u:u + w].mean() > 0.5 for u, w, v0, v1 in
           zip(res.columns["u"], res.columns["width"], res.columns["v_top"], res.columns["v_bottom"])]
    assert any(hit), "the int8 model puts no UON stixel on the 30 cm box at 15 m"


def test_shipped_int8_model_was_quantised_from_the_shipped_float_model():
    q = load_checked(resolve_model_path(INT8_MODEL), ["CPUExecutionProvider"], (1, 1))
    assert q.metadata["quantised_from_sha256"] == file_sha256(resolve_model_path(FLOAT_MODEL))
    assert q.stale is None


def test_an_int8_copy_of_an_older_float_model_is_reported(tmp_path, train_folder, oracle_model, caplog):
    src = tmp_path / "uon.onnx"
    src.write_bytes(pathlib.Path(oracle_model).read_bytes())
    out = tmp_path / "uon_int8.onnx"
    quantize(src, out, str(train_folder), "train", frames=1)
    assert load_checked(out, ["CPUExecutionProvider"], (1, 1)).stale is None
    model = onnx.load(str(src))
    model.metadata_props.add(key="retrained", value="yes")  # other bytes: a retrained float model
    onnx.save(model, str(src))
    with caplog.at_level("WARNING"):
        stale = load_checked(out, ["CPUExecutionProvider"], (1, 1)).stale
    assert stale and "lostcargo quantize" in stale and str(src) in stale
    assert stale in caplog.text
