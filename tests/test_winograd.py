"""Winograd F(4×4, 3×3): the convolution itself to rounding, the student converted without
changing its outputs or its checkpoint, and the choices that are refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from nser.core.errors import ConfigError
from nser.deploy.winograd import WinogradConv2d, eligible, to_winograd
from nser.models.student import StudentModule, StudentNet


def _randomise_batch_norm(net: nn.Module) -> None:
    g = torch.Generator().manual_seed(1)
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(torch.rand(n, generator=g) - 0.5)
            m.running_var.copy_(torch.rand(n, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(n, generator=g) + 0.5)
            m.bias.data.copy_(torch.rand(n, generator=g) - 0.5)


@pytest.mark.parametrize(
    ("c", "k", "h", "w", "pad", "bias", "n"),
    [(3, 5, 9, 13, 1, True, 2), (8, 4, 6, 6, 0, False, 1), (16, 7, 11, 4, 1, True, 1)],
)
def test_equals_the_direct_convolution(c, k, h, w, pad, bias, n):
    torch.manual_seed(0)
    conv = nn.Conv2d(c, k, 3, padding=pad, bias=bias).eval()
    x = torch.randn(n, c, h, w)
    with torch.no_grad():
        ref, out = conv(x), WinogradConv2d(conv)(x)
    assert out.shape == ref.shape
    assert (out - ref).abs().max() <= 1e-5 * ref.abs().max()


def test_only_stride_one_3x3_convolutions_are_converted():
    assert eligible(nn.Conv2d(32, 8, 3, padding=1))
    assert not eligible(nn.Conv2d(16, 8, 3))  # too few channels by default
    assert eligible(nn.Conv2d(16, 8, 3), min_channels=16)
    for conv in (
        nn.Conv2d(32, 8, 5),
        nn.Conv2d(32, 8, 3, stride=2),
        nn.Conv2d(32, 8, 3, dilation=2),
        nn.Conv2d(32, 32, 3, groups=32),
        nn.Conv2d(32, 8, 3, padding=1, padding_mode="reflect"),
    ):
        assert not eligible(conv)
    with pytest.raises(ValueError, match="stride-1 3×3"):
        WinogradConv2d(nn.Conv2d(32, 8, 3, stride=2))


def test_the_paper_student_converted_keeps_its_features():
    torch.manual_seed(0)
    net = StudentNet().eval()
    _randomise_batch_norm(net)
    fast, n = to_winograd(net)
    assert n == 4  # 32→64, 64→128, 128→256, 256→512
    assert sum(isinstance(m, nn.BatchNorm2d) for m in fast.modules()) == 0
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.modules()) == 6  # original untouched
    x = torch.randn(1, 3, 96, 96)  # any input size the network accepts
    with torch.no_grad():
        ref, out = net.features(x), fast.features(x)
    assert (out - ref).abs().max() <= 1e-5 * ref.abs().max()


def test_student_module_winograd_inference():
    torch.manual_seed(0)
    module = StudentModule(arch="student", bounds="sim", image_size=64).eval()
    _randomise_batch_norm(module.net)
    keys = set(module.state_dict())
    rgb = (np.random.default_rng(0).random((36, 64, 3)) * 255).astype(np.uint8)
    module.set_inference_precision("fp32")
    ref = module.predict_pcmd(rgb, rounded=False)
    assert module.set_inference_precision("auto", "winograd") == "fp32"
    assert module.inference_conv == "winograd"
    np.testing.assert_allclose(module.predict_pcmd(rgb, rounded=False), ref, atol=1e-3)
    assert set(module.state_dict()) == keys  # the converted copy is not part of the checkpoint
    with pytest.raises(ConfigError, match="conv=winograd runs in fp32"):
        module.set_inference_precision("bf16", "winograd")
    with pytest.raises(ConfigError, match="controller.conv"):
        module.set_inference_precision("fp32", "fft")
    module.set_inference_precision("fp32")
    assert module.inference_conv == "direct"


def test_controller_refuses_winograd_outside_torch(tmp_path):
    from nser.flight.student_controller import StudentController

    ckpt = tmp_path / "s.ckpt"
    ckpt.write_bytes(b"")  # never read: the choice is refused first
    with pytest.raises(ConfigError, match="conv='winograd' is a torch algorithm"):
        StudentController.from_config(
            {"checkpoint": str(ckpt), "runtime": "openvino", "conv": "winograd"}, None
        )


def test_bias_and_padding_survive_odd_sizes():
    torch.manual_seed(3)
    conv = nn.Conv2d(4, 2, 3, padding=(1, 0)).eval()
    x = torch.randn(1, 4, 5, 7)
    with torch.no_grad():
        torch.testing.assert_close(
            WinogradConv2d(conv)(x),
            F.conv2d(x, conv.weight, conv.bias, padding=(1, 0)),
            atol=1e-5,
            rtol=1e-5,
        )
