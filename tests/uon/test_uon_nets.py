"""UON networks: shapes at any size, bilinear deconvolution, ONNX export parity."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from services.uon.export import export_onnx, parity  # noqa: E402
from services.uon.nets import ARCHS, WithSoftmax, bilinear_kernel, build, channel_softmax  # noqa: E402

TINY = {"fast": 4, "googlenet": 0.125}


@pytest.mark.parametrize("arch", ARCHS)
@pytest.mark.parametrize("hw", [(64, 128), (37, 70)])
def test_logits_and_probs_at_input_size(arch, hw):
    torch.manual_seed(0)
    net = build(arch, TINY[arch]).eval()
    x = torch.rand(2, 3, *hw) * 255
    with torch.no_grad():
        logits = net(x)
        probs = WithSoftmax(net)(x)
    assert logits.shape == (2, 3, *hw)
    assert probs.shape == (2, 3, *hw)
    assert torch.allclose(probs.sum(1), torch.ones(2, *hw), atol=1e-5)
    assert probs.min() >= 0


def test_channel_softmax_matches_torch():
    z = torch.randn(2, 3, 5, 7) * 20
    assert torch.allclose(channel_softmax(z), torch.softmax(z, 1), atol=1e-6)


def test_bilinear_kernel_upsamples_a_ramp_linearly():
    deconv = torch.nn.ConvTranspose2d(1, 1, 4, 2, 1, bias=False)
    with torch.no_grad():
        deconv.weight.copy_(bilinear_kernel(1, 4))
        ramp = torch.arange(8, dtype=torch.float32).view(1, 1, 1, 8).repeat(1, 1, 8, 1)
        up = deconv(ramp)[0, 0]
    assert up.shape == (16, 16)
    # away from the zero-padded borders the upsampled ramp is linear with slope 1/2 per pixel
    inner = up[4:12, 2:14]
    assert torch.allclose(inner[:, 1:] - inner[:, :-1], torch.full((8, 11), 0.5), atol=1e-5)
    # channels do not mix
    w = bilinear_kernel(3, 16)
    assert w[0, 1].abs().sum() == 0 and w[2, 2].sum() > 0


def test_googlenet_has_bilinear_initialised_deconvolutions():
    net = build("googlenet", 0.125)
    assert torch.allclose(net.up8.weight, bilinear_kernel(3, 16))
    assert not net.up8.weight.requires_grad and net.up16.weight.requires_grad


def test_unknown_arch_is_named():
    with pytest.raises(ValueError, match="resnet"):
        build("resnet")


@pytest.mark.parametrize("arch", ARCHS)
def test_export_parity_with_onnxruntime(arch, tmp_path):
    torch.manual_seed(1)
    net = build(arch, TINY[arch]).eval()
    # non-trivial batch-norm statistics so the fused graph is really checked
    for mod in net.modules():
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.running_mean.uniform_(-0.5, 0.5)
            mod.running_var.uniform_(0.5, 2.0)
    path = export_onnx(net, tmp_path / "m.onnx", metadata={"arch": arch})
    assert parity(net, path, hw=(72, 136)) <= 1e-4
    # dynamic height and width: another size runs and agrees too
    assert parity(net, path, hw=(45, 91), seed=3) <= 1e-4


def test_export_writes_metadata(tmp_path):
    import onnxruntime as ort

    net = build("fast", 4).eval()
    path = export_onnx(net, tmp_path / "m.onnx", metadata={"arch": "fast", "validation": {"ap": 0.5}})
    meta = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    assert meta["arch"] == "fast" and '"ap": 0.5' in meta["validation"]
