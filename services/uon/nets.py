"""UON network definitions (torch). Imported only by training, export and tests.

Two fully convolutional architectures map an RGB image (N, 3, H, W), float32 values 0..255, to
class logits (N, 3, H, W) in :data:`proto.messages.UON_CLASSES` order (free space, obstacle,
background). Both accept any H, W (no multiple-of-32 constraint): decoder stages are resized or
cropped to their skip input.

- ``fast`` (default): a light encoder-decoder for the CPU. A strided encoder down to 1/16 with
  dilated depthwise-separable residual blocks for context, a decoder that adds skips from 1/8, 1/4
  and 1/2, logits at 1/2 resolution and a bilinear upsampling to the input size. The 1/2 skip
  keeps obstacles only a few pixels tall resolvable.
- ``googlenet``: the paper's FCN on a GoogLeNet (Inception v1) encoder, written here from the
  published layer table, with FCN-8s style skip layers (score layers on inception 3b, 4e, 5b) and
  transposed convolutions initialised with bilinear weights. ``width`` scales every channel count
  (1.0 = the original GoogLeNet widths); no pretrained weights are used. Batch normalisation
  after every convolution replaces GoogLeNet's local response normalisation, since we train from
  scratch; the auxiliary classifiers are left out (they serve ImageNet classification training).

Normalisation (mean/std) is inside the networks so the exported graph takes raw pixel values.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

ARCHS = ("fast", "googlenet")
N_CLASSES = 3

# ImageNet statistics in 0..255 units; any fixed affine map would do since we train from scratch,
# it only keeps the first layer's inputs near zero mean and unit variance.
_MEAN = (123.7, 116.3, 103.5)
_STD = (58.4, 57.1, 57.4)


class _Normalise(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1))
        self.register_buffer("inv_std", 1.0 / torch.tensor(_STD).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) * self.inv_std


def _cbr(cin: int, cout: int, k: int = 3, stride: int = 1, dilation: int = 1, groups: int = 1) -> nn.Sequential:
    pad = dilation * (k - 1) // 2
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, pad, dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class _SepBlock(nn.Module):
    """Residual depthwise-separable block: dw 3x3 (dilated) -> BN -> ReLU -> pw 1x1 -> BN, + x."""

    def __init__(self, ch: int, dilation: int = 1) -> None:
        super().__init__()
        self.dw = _cbr(ch, ch, 3, 1, dilation, groups=ch)
        self.pw = nn.Sequential(nn.Conv2d(ch, ch, 1, bias=False), nn.BatchNorm2d(ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.pw(self.dw(x)))


def _up_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)


class UonFast(nn.Module):
    """CPU-fast encoder-decoder; ``width`` is the channel count at 1/2 resolution."""

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        w = width
        self.norm = _Normalise()
        self.enc1 = _cbr(3, w, 3, 2)                                            # 1/2
        self.enc2 = nn.Sequential(_cbr(w, 2 * w, 3, 2), _SepBlock(2 * w))        # 1/4
        self.enc3 = nn.Sequential(_cbr(2 * w, 4 * w, 3, 2), _SepBlock(4 * w), _SepBlock(4 * w, 2))  # 1/8
        self.enc4 = nn.Sequential(_cbr(4 * w, 6 * w, 3, 2), _SepBlock(6 * w, 2), _SepBlock(6 * w, 4),
                                  _SepBlock(6 * w, 8))                            # 1/16, wide context
        self.lat4 = _cbr(6 * w, 4 * w, 1)
        self.dec3 = _SepBlock(4 * w)
        self.lat3 = _cbr(4 * w, 2 * w, 1)
        self.dec2 = _SepBlock(2 * w)
        self.lat2 = _cbr(2 * w, w, 1)
        self.dec1 = _SepBlock(w)
        self.head = nn.Conv2d(w, N_CLASSES, 1)

    def half_logits(self, x: torch.Tensor) -> torch.Tensor:
        """Logits at 1/2 resolution (ceil of H/2, W/2)."""
        e1 = self.enc1(self.norm(x))
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e4 = self.enc4(e3)
        d3 = self.dec3(_up_to(self.lat4(e4), e3) + e3)
        d2 = self.dec2(_up_to(self.lat3(d3), e2) + e2)
        d1 = self.dec1(_up_to(self.lat2(d2), e1) + e1)
        return self.head(d1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits at the input size (training)."""
        return F.interpolate(self.half_logits(x), size=x.shape[-2:], mode="bilinear", align_corners=False)

    def probs(self, x: torch.Tensor) -> torch.Tensor:
        """Probabilities at the input size: softmax at 1/2 resolution, then bilinear upsampling.

        Interpolated probabilities still sum to one; doing the softmax on a quarter of the pixels
        saves most of the head's cost on a CPU.
        """
        p = channel_softmax(self.half_logits(x))
        return F.interpolate(p, size=x.shape[-2:], mode="bilinear", align_corners=False)


# ---- the paper's FCN-GoogLeNet ------------------------------------------------------------------

# Inception v1 modules: (1x1, 3x3 reduce, 3x3, 5x5 reduce, 5x5, pool proj), Szegedy et al. 2015, Table 1.
_INCEPTION = {
    "3a": (64, 96, 128, 16, 32, 32), "3b": (128, 128, 192, 32, 96, 64),
    "4a": (192, 96, 208, 16, 48, 64), "4b": (160, 112, 224, 24, 64, 64), "4c": (128, 128, 256, 24, 64, 64),
    "4d": (112, 144, 288, 32, 64, 64), "4e": (256, 160, 320, 32, 128, 128),
    "5a": (256, 160, 320, 32, 128, 128), "5b": (384, 192, 384, 48, 128, 128),
}


def _scaled(c: int, width: float) -> int:
    return max(4, int(round(c * width)))


class _Inception(nn.Module):
    def __init__(self, cin: int, spec: tuple[int, ...], width: float) -> None:
        super().__init__()
        c1, r3, c3, r5, c5, pp = (_scaled(c, width) for c in spec)
        self.b1 = _cbr(cin, c1, 1)
        self.b3 = nn.Sequential(_cbr(cin, r3, 1), _cbr(r3, c3, 3))
        self.b5 = nn.Sequential(_cbr(cin, r5, 1), _cbr(r5, c5, 5))
        self.bp = nn.Sequential(nn.MaxPool2d(3, 1, 1), _cbr(cin, pp, 1))
        self.out_channels = c1 + c3 + c5 + pp

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.b1(x), self.b3(x), self.b5(x), self.bp(x)], 1)


def bilinear_kernel(channels: int, k: int) -> torch.Tensor:
    """ConvTranspose2d weight (channels, channels, k, k) that upsamples each channel bilinearly."""
    factor = (k + 1) // 2
    centre = factor - 1 if k % 2 == 1 else factor - 0.5
    r = torch.arange(k, dtype=torch.float32)
    filt1 = 1 - (r - centre).abs() / factor
    filt = filt1[:, None] * filt1[None, :]
    w = torch.zeros(channels, channels, k, k)
    for c in range(channels):
        w[c, c] = filt
    return w


def _bilinear_deconv(channels: int, factor: int, learnable: bool) -> nn.ConvTranspose2d:
    # kernel 2f, stride f, padding f/2: output = input * f exactly, then cropped to the skip's size
    deconv = nn.ConvTranspose2d(channels, channels, 2 * factor, factor, factor // 2, bias=False)
    with torch.no_grad():
        deconv.weight.copy_(bilinear_kernel(channels, 2 * factor))
    deconv.weight.requires_grad_(learnable)
    return deconv


def _crop_to(x: torch.Tensor, h: int, w: int) -> torch.Tensor:
    return x[:, :, :h, :w]


class UonGoogLeNet(nn.Module):
    """FCN-8s on a GoogLeNet encoder (paper §III-A). ``width`` scales the channel counts."""

    def __init__(self, width: float = 1.0) -> None:
        super().__init__()
        s = lambda c: _scaled(c, width)  # noqa: E731
        self.norm = _Normalise()
        # ceil_mode pooling keeps every stage at ceil(H / 2^k), so upsampled maps cover their skips
        self.stem = nn.Sequential(
            _cbr(3, s(64), 7, 2), nn.MaxPool2d(3, 2, 1, ceil_mode=True),          # 1/4
            _cbr(s(64), s(64), 1), _cbr(s(64), s(192), 3), nn.MaxPool2d(3, 2, 1, ceil_mode=True),  # 1/8
        )
        blocks: dict[str, _Inception] = {}
        cin = s(192)
        for name, spec in _INCEPTION.items():
            blocks[name] = _Inception(cin, spec, width)
            cin = blocks[name].out_channels
        self.inc = nn.ModuleDict(blocks)
        self.pool = nn.MaxPool2d(3, 2, 1, ceil_mode=True)
        self.score8 = nn.Conv2d(self.inc["3b"].out_channels, N_CLASSES, 1)
        self.score16 = nn.Conv2d(self.inc["4e"].out_channels, N_CLASSES, 1)
        self.score32 = nn.Conv2d(self.inc["5b"].out_channels, N_CLASSES, 1)
        # FCN practice: skip scores start at zero so training begins from the coarse prediction
        for conv in (self.score8, self.score16):
            nn.init.zeros_(conv.weight)
            nn.init.zeros_(conv.bias)
        self.up32 = _bilinear_deconv(N_CLASSES, 2, learnable=True)
        self.up16 = _bilinear_deconv(N_CLASSES, 2, learnable=True)
        self.up8 = _bilinear_deconv(N_CLASSES, 8, learnable=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        f = self.stem(self.norm(x))
        f = self.inc["3b"](self.inc["3a"](f))
        f8 = f
        f = self.pool(f)
        for name in ("4a", "4b", "4c", "4d", "4e"):
            f = self.inc[name](f)
        f16 = f
        f = self.pool(f)
        f32 = self.inc["5b"](self.inc["5a"](f))
        s16 = self.score16(f16)
        s = _crop_to(self.up32(self.score32(f32)), s16.shape[-2], s16.shape[-1]) + s16
        s8 = self.score8(f8)
        s = _crop_to(self.up16(s), s8.shape[-2], s8.shape[-1]) + s8
        return _crop_to(self.up8(s), h, w)


def build(arch: str = "fast", width: float | None = None) -> nn.Module:
    """The network ``arch`` (one of :data:`ARCHS`) with its channel ``width`` (None = default)."""
    if arch == "fast":
        return UonFast(int(width) if width else 16)
    if arch == "googlenet":
        return UonGoogLeNet(float(width) if width else 1.0)
    raise ValueError(f"unknown UON architecture {arch!r}; choose one of {ARCHS}")


class WithSoftmax(nn.Module):
    """The deployed graph: raw RGB (N, 3, H, W) 0..255 -> class probabilities (N, 3, H, W)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        probs = getattr(self.net, "probs", None)
        return probs(x) if probs is not None else channel_softmax(self.net(x))


def channel_softmax(logits: torch.Tensor) -> torch.Tensor:
    """Softmax over dim 1 spelled out in elementwise ops.

    onnxruntime's Softmax on axis 1 of an NCHW tensor transposes internally and took ~50 ms of a
    ~75 ms forward pass at 1024x512 on two cores; max / exp / sum / div run in a few ms.
    """
    z = logits - logits.amax(dim=1, keepdim=True)
    e = torch.exp(z)
    return e / e.sum(dim=1, keepdim=True)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def macs_estimate(net: nn.Module, height: int, width: int) -> float:
    """Multiply-accumulates of one forward pass at (height, width), counted with hooks on convs."""
    total = [0.0]

    def hook(mod: nn.Module, _inp, out) -> None:
        k = math.prod(mod.kernel_size)
        cin = mod.in_channels // mod.groups
        if isinstance(mod, nn.ConvTranspose2d):
            total[0] += _inp[0].numel() / _inp[0].shape[0] * mod.out_channels * k / mod.groups
        else:
            total[0] += out.numel() / out.shape[0] * cin * k

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    was_training = net.training
    net.eval()
    with torch.no_grad():
        net(torch.zeros(1, 3, height, width))
    net.train(was_training)
    for h in handles:
        h.remove()
    return total[0]
