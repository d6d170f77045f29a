"""Fixtures of the UON tests: tiny ONNX models with known behaviour."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from services.uon.export import export_onnx  # noqa: E402
from services.uon.nets import build  # noqa: E402


class ColourOracle(torch.nn.Module):
    """Logits from colour alone: red pixels are obstacle, grey ones free space, black background.

    free = 0.1·G − 5, obstacle = 0.1·(R − G) − 5, background = 0 (for (255,0,0), (100,100,100), (0,0,0)
    the winning class has a margin of at least 5 logits).
    """

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 3, 1)
        with torch.no_grad():
            self.conv.weight.zero_()
            self.conv.weight[0, 1] = 0.1
            self.conv.weight[1, 0] = 0.1
            self.conv.weight[1, 1] = -0.1
            self.conv.bias.copy_(torch.tensor([-5.0, -5.0, 0.0]))

    def forward(self, x):
        return self.conv(x)


@pytest.fixture(scope="session")
def oracle_model(tmp_path_factory):
    return export_onnx(ColourOracle().eval(), tmp_path_factory.mktemp("oracle") / "oracle.onnx")


@pytest.fixture(scope="session")
def random_model(tmp_path_factory):
    torch.manual_seed(0)
    return export_onnx(build("fast", 4).eval(), tmp_path_factory.mktemp("random") / "random.onnx")
