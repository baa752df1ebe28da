"""Surround-view encoder: DLA-34-style Deep Layer Aggregation with DLA-up / IDA-up (paper §3.2.2).

Follows Yu et al., "Deep Layer Aggregation" and CenterNet's ``DLASeg`` with plain 3x3 convolutions in
place of deformable ones and bilinear resizing in place of the grouped transposed convolutions, so
that the whole network exports to ONNX. Weights are shared over the four fisheye views, which come
batched as ``[B*4, 3, Hs, Ws]``; the output is the stride-4 aggregated feature map.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_bn_relu(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual (ResNet basic block)."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None) -> torch.Tensor:
        residual = x if residual is None else residual
        out = F.relu(self.bn1(self.conv1(x)), inplace=True)
        return F.relu(self.bn2(self.conv2(out)) + residual, inplace=True)


class Root(nn.Module):
    """Aggregation node: 1x1 conv over the concatenated children."""

    def __init__(self, cin: int, cout: int, residual: bool = False) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, 1, 0, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.residual = residual

    def forward(self, *children: torch.Tensor) -> torch.Tensor:
        x = self.bn(self.conv(torch.cat(children, 1)))
        if self.residual:
            x = x + children[0]
        return F.relu(x, inplace=True)


class Tree(nn.Module):
    """Hierarchical deep aggregation tree of ``levels`` levels (DLA §3.2)."""

    def __init__(self, levels: int, cin: int, cout: int, stride: int = 1, level_root: bool = False,
                 root_dim: int = 0) -> None:
        super().__init__()
        if root_dim == 0:
            root_dim = 2 * cout
        if level_root:
            root_dim += cin
        if levels == 1:
            self.tree1: nn.Module = BasicBlock(cin, cout, stride)
            self.tree2: nn.Module = BasicBlock(cout, cout, 1)
            self.root = Root(root_dim, cout)
        else:
            self.tree1 = Tree(levels - 1, cin, cout, stride, root_dim=0)
            self.tree2 = Tree(levels - 1, cout, cout, root_dim=root_dim + cout)
        self.levels = levels
        self.level_root = level_root
        self.downsample = nn.MaxPool2d(stride, stride=stride) if stride > 1 else None
        self.project = (nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout))
                        if cin != cout else None)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None,
                children: list[torch.Tensor] | None = None) -> torch.Tensor:
        children = [] if children is None else children
        bottom = self.downsample(x) if self.downsample is not None else x
        residual = self.project(bottom) if self.project is not None else bottom
        if self.level_root:
            children.append(bottom)
        x1 = self.tree1(x, residual)
        if self.levels == 1:
            x2 = self.tree2(x1)
            return self.root(x2, x1, *children)
        children.append(x1)
        return self.tree2(x1, children=children)


class DLABase(nn.Module):
    """DLA backbone: six levels at strides (1, 2, 4, 8, 16, 32) x ``stem_stride``; returns all six maps."""

    def __init__(self, channels: tuple[int, ...], levels: tuple[int, ...], stem_kernel: int = 7,
                 stem_stride: int = 1) -> None:
        super().__init__()
        self.channels = tuple(channels)
        self.base = conv_bn_relu(3, channels[0], stem_kernel, stem_stride)
        self.level0 = nn.Sequential(*[conv_bn_relu(channels[0], channels[0]) for _ in range(levels[0])])
        self.level1 = nn.Sequential(conv_bn_relu(channels[0], channels[1], stride=2),
                                    *[conv_bn_relu(channels[1], channels[1]) for _ in range(levels[1] - 1)])
        self.level2 = Tree(levels[2], channels[1], channels[2], 2, level_root=False)
        self.level3 = Tree(levels[3], channels[2], channels[3], 2, level_root=True)
        self.level4 = Tree(levels[4], channels[3], channels[4], 2, level_root=True)
        self.level5 = Tree(levels[5], channels[4], channels[5], 2, level_root=True)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.level0(self.base(x))
        out = [x]
        for lvl in (self.level1, self.level2, self.level3, self.level4, self.level5):
            x = lvl(x)
            out.append(x)
        return out


def resize_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Bilinear resize of ``x`` (N, C, h, w) to the spatial size of ``ref``."""
    if x.shape[-2:] == ref.shape[-2:]:
        return x
    return F.interpolate(x, size=(int(ref.shape[-2]), int(ref.shape[-1])), mode="bilinear", align_corners=False)


class IDAUp(nn.Module):
    """Iterative deep aggregation: project each coarser map to ``cout``, upsample, merge into the finer one.

    The projection is a 1x1 conv (CenterNet's is a 3x3 deformable conv): the 3x3 ``node`` conv after the
    merge already mixes space, and the 1x1 projection took about a tenth of the CPU time of ``small``.
    """

    def __init__(self, cout: int, channels: list[int]) -> None:
        super().__init__()
        self.proj = nn.ModuleList([conv_bn_relu(c, cout, k=1) for c in channels[1:]])
        self.node = nn.ModuleList([conv_bn_relu(cout, cout) for _ in channels[1:]])

    def forward(self, layers: list[torch.Tensor], startp: int, endp: int) -> None:
        for i in range(startp + 1, endp):
            k = i - startp - 1
            layers[i] = resize_to(self.proj[k](layers[i]), layers[i - 1])
            layers[i] = self.node[k](layers[i] + layers[i - 1])


class DLAUp(nn.Module):
    """DLA-up: a cascade of IDA-ups from the coarsest level down to ``layers[0]``."""

    def __init__(self, channels: list[int]) -> None:
        super().__init__()
        channels = list(channels)
        in_channels = list(channels)
        self.idas = nn.ModuleList()
        for i in range(len(channels) - 1):
            j = -i - 2
            self.idas.append(IDAUp(channels[j], in_channels[j:]))
            in_channels[j + 1:] = [channels[j]] * len(in_channels[j + 1:])

    def forward(self, layers: list[torch.Tensor]) -> list[torch.Tensor]:
        layers = list(layers)
        out = [layers[-1]]
        for i, ida in enumerate(self.idas):
            ida(layers, len(layers) - i - 2, len(layers))
            out.insert(0, layers[-1])
        return out


class SurroundViewEncoder(nn.Module):
    """DLA backbone + DLA-up + IDA-up (CenterNet ``DLASeg``): images -> stride-4 features.

    Input ``[N, 3, Hs, Ws]`` normalised RGB; output ``[N, C, Hs/4, Ws/4]`` (C = channels of the stride-4 level).
    """

    def __init__(self, channels: tuple[int, ...], levels: tuple[int, ...], stem_kernel: int = 7,
                 stem_stride: int = 1) -> None:
        super().__init__()
        self.base = DLABase(channels, levels, stem_kernel, stem_stride)
        self.first_level = 2 if stem_stride == 1 else 1  # the level at stride 4
        ch = list(channels[self.first_level:])
        self.dla_up = DLAUp(ch)
        self.ida_up = IDAUp(ch[0], ch[:-1])
        self.out_channels = ch[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feats = self.base(x)[self.first_level:]
        agg = self.dla_up(feats)
        y = list(agg[:-1])
        self.ida_up(y, 0, len(y))
        return y[-1]
