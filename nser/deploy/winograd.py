"""Winograd F(4×4, 3×3) convolutions: the same network in fp32 with fewer multiplications.

Why: the paper's student spends 8.0 of its 8.45 GFLOPs a frame in its four 3×3 convolutions,
and at batch 1 oneDNN already runs them near the CPU's fp32 peak, so a faster *runtime* cannot
make it much faster. Winograd's minimal filtering (Lavin & Gray, "Fast Algorithms for
Convolutional Neural Networks", CVPR 2016) computes each 4×4 output tile of a 3×3 convolution
from a 6×6 input tile with 36 multiplications per channel pair instead of 144: the input tiles
and the filters are transformed (``Bᵀ d B``, ``G g Gᵀ``), multiplied element by element, which
over the channels is one batched matrix product (36 products of K×C by C×tiles), and
transformed back (``Aᵀ m A``). The filter transform is done once, when the network is converted.

The result is the convolution itself, not an approximation of the network: in fp32 it differs
from the direct convolution by rounding only (about 1e-5 of the output's range, from the
transforms' coefficients up to 8; ``tests/test_winograd.py``). Batch norm is folded into the
convolution first (``torch.nn.utils.fusion.fuse_conv_bn_eval``), so a converted network is for
inference only. :func:`to_winograd` converts every eligible convolution of a network (stride 1,
3×3, no groups or dilation, zero padding, at least ``min_channels`` input channels: the
transforms are memory-bound and pay off only over enough channels).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

M = 4  # output tile side
R = 3  # filter side
A = M + R - 1  # input tile side (6)

# F(4×4, 3×3) at the interpolation points 0, ±1, ±2 and ∞ (Lavin & Gray 2016, section 4.2)
_BT = [
    [4, 0, -5, 0, 1, 0],
    [0, -4, -4, 1, 1, 0],
    [0, 4, -4, -1, 1, 0],
    [0, -2, -1, 2, 1, 0],
    [0, 2, -1, -2, 1, 0],
    [0, 4, 0, -5, 0, 1],
]
_G = [
    [1 / 4, 0, 0],
    [-1 / 6, -1 / 6, -1 / 6],
    [-1 / 6, 1 / 6, -1 / 6],
    [1 / 24, 1 / 12, 1 / 6],
    [1 / 24, -1 / 12, 1 / 6],
    [0, 0, 1],
]
_AT = [
    [1, 1, 1, 1, 1, 0],
    [0, 1, -1, 2, -2, 0],
    [0, 1, 1, 4, 4, 0],
    [0, 1, -1, 8, -8, 1],
]


def eligible(conv: nn.Module, min_channels: int = 32) -> bool:
    """Whether ``conv`` is a convolution :class:`WinogradConv2d` computes exactly."""
    return (
        type(conv) is nn.Conv2d
        and conv.kernel_size == (R, R)
        and conv.stride == (1, 1)
        and conv.dilation == (1, 1)
        and conv.groups == 1
        and conv.padding_mode == "zeros"
        and isinstance(conv.padding, tuple)
        and conv.in_channels >= min_channels
    )


class WinogradConv2d(nn.Module):
    """A stride-1 3×3 ``nn.Conv2d`` (batch norm already folded in) computed by F(4×4, 3×3).

    Inference only, fp32 (the transforms are done in fp32 whatever the input's dtype), any batch
    size and input size; the output equals the convolution's to rounding.
    """

    def __init__(self, conv: nn.Conv2d) -> None:
        super().__init__()
        if not eligible(conv, min_channels=1):
            raise ValueError(f"{conv} is not a stride-1 3×3 convolution without groups")
        self.in_channels, self.out_channels = conv.in_channels, conv.out_channels
        self.padding = tuple(int(p) for p in conv.padding)
        bt, g, at = (torch.tensor(t, dtype=torch.float64) for t in (_BT, _G, _AT))
        w = conv.weight.detach().to(torch.float64)  # (K, C, 3, 3)
        u = torch.einsum("ij,kcjl,ml->imkc", g, w, g)  # (6, 6, K, C)
        k, c = self.out_channels, self.in_channels
        self.register_buffer("u", u.reshape(A * A, k, c).float().contiguous())
        self.register_buffer("b2", torch.kron(bt, bt).float())  # (36, 36): vec(Bᵀ d B)
        self.register_buffer("a2", torch.kron(at, at).float())  # (16, 36): vec(Aᵀ m A)
        bias = conv.bias.detach() if conv.bias is not None else torch.zeros(k)
        self.register_buffer("bias", bias.float().view(1, k, 1, 1).clone())

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, F(4×4, 3×3), padding={self.padding}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        n, c, h, w = x.shape
        ph, pw = self.padding
        ho, wo = h + 2 * ph - R + 1, w + 2 * pw - R + 1
        th, tw = -(-ho // M), -(-wo // M)  # tiles down and across
        # zero padding: the convolution's own, then up to whole tiles (cropped off at the end)
        x = F.pad(x, (pw, tw * M + R - 1 - w - pw, ph, th * M + R - 1 - h - ph)).contiguous()
        hp, wp = x.shape[2:]
        # every 6×6 input tile, overlapping by 2, as (tile row i, tile col j, C, N, th, tw)
        d = x.as_strided((A, A, c, n, th, tw), (wp, 1, hp * wp, c * hp * wp, M * wp, M))
        v = (self.b2 @ d.reshape(A * A, -1)).view(A * A, c, n * th * tw)
        m = torch.bmm(self.u, v)  # (36, K, tiles): the element-wise products summed over C
        k = self.out_channels
        y = (self.a2 @ m.view(A * A, -1)).view(M, M, k, n, th, tw)
        y = y.permute(3, 2, 4, 0, 5, 1).reshape(n, k, th * M, tw * M)
        return y[:, :, :ho, :wo] + self.bias


def _convert(seq: nn.Sequential, min_channels: int) -> tuple[nn.Sequential, int]:
    mods, out, n = list(seq), [], 0
    i = 0
    while i < len(mods):
        mod = mods[i]
        if isinstance(mod, nn.Conv2d) and i + 1 < len(mods) and type(mods[i + 1]) is nn.BatchNorm2d:
            mod = fuse_conv_bn_eval(mod, mods[i + 1])
            i += 1
        if eligible(mod, min_channels):
            mod, n = WinogradConv2d(mod), n + 1
        elif isinstance(mod, nn.Sequential):
            mod, k = _convert(mod, min_channels)
            n += k
        elif not isinstance(mod, nn.Conv2d):
            n += _convert_children(mod, min_channels)
        out.append(mod)
        i += 1
    return nn.Sequential(*out), n


def _convert_children(module: nn.Module, min_channels: int) -> int:
    n = 0
    for name, child in module.named_children():
        if isinstance(child, nn.Sequential):
            new, k = _convert(child, min_channels)
            setattr(module, name, new)
            n += k
        else:
            n += _convert_children(child, min_channels)
    return n


def to_winograd(net: nn.Module, min_channels: int = 32) -> tuple[nn.Module, int]:
    """A copy of ``net`` for fp32 inference: each Conv2d-BatchNorm2d pair inside an
    ``nn.Sequential`` folded, and each eligible convolution computed by F(4×4, 3×3).

    Returns the copy (eval mode, gradients off) and how many convolutions it computes by
    Winograd; ``net`` itself is left as it is.
    """
    out = copy.deepcopy(net).eval().float().to(memory_format=torch.contiguous_format)
    if isinstance(out, nn.Sequential):
        out, n = _convert(out, min_channels)
    else:
        n = _convert_children(out, min_channels)
    for p in out.parameters():
        p.requires_grad_(False)
    return out.eval(), n
