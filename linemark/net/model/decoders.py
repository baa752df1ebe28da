"""Multi-task decoders (paper §3.2.3, Fig. 5).

* :class:`BoundaryAwareAttention`: 1x1 conv (reduce) -> 7x7 conv (local relations) -> GELU -> 1x1 conv
  (restore) -> sigmoid; the result gates the features.
* :class:`SegmentationDecoder`: fused stride-4 BEV features -> boundary-aware attention -> upsampling with
  shallow skips from the BEV image (the painted lines are 1-3 px wide at the network's BEV scale) ->
  per-class logits ``[B, C, Hb, Wb]``.
* :class:`CenterNetHead`: centre heatmap (1 class: vehicle), centre offset and width/height, at stride 4
  on each fisheye view.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from linemark.net.model.dla import conv_bn_relu, resize_to


class BoundaryAwareAttention(nn.Module):
    """``x * sigmoid(restore(GELU(conv7x7(reduce(x)))))``; shape preserving ``[B, C, H, W]``."""

    def __init__(self, ch: int, reduce: int = 2) -> None:
        super().__init__()
        r = max(4, ch // reduce)
        self.reduce = nn.Conv2d(ch, r, 1)
        self.local = nn.Conv2d(r, r, 7, padding=3)
        self.restore = nn.Conv2d(r, ch, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(self.restore(F.gelu(self.local(self.reduce(x)))))


def separable_bn_relu(cin: int, cout: int) -> nn.Sequential:
    """Depthwise 3x3 + BN + ReLU, then pointwise 1x1 + BN + ReLU (MobileNet's separable block)."""
    return nn.Sequential(nn.Conv2d(cin, cin, 3, 1, 1, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(inplace=True),
                         conv_bn_relu(cin, cout, k=1))


class SegmentationDecoder(nn.Module):
    """Fused features ``[B, Cin, Hb/4, Wb/4]`` + BEV image ``[B, 3, Hb, Wb]`` -> logits ``[B, C, Hb, Wb]``.

    ``fullres="separable"`` makes the two upsampling stages (stride 2 and stride 1) depthwise-separable:
    the full-resolution 3x3 conv was the single most expensive node of ``small`` on CPU (about a tenth
    of the graph), at a ninth of its multiply-adds.
    """

    def __init__(self, cin: int, ch: int, num_classes: int, fullres: str = "conv") -> None:
        super().__init__()
        skip1, skip2 = max(4, ch // 4), max(4, ch // 2)
        self.inp = conv_bn_relu(cin, ch)
        self.attn = BoundaryAwareAttention(ch)
        self.skip_full = conv_bn_relu(3, skip1)  # stride 1
        self.skip_half = conv_bn_relu(skip1, skip2, stride=2)  # stride 2
        c2 = ch // 2 if ch >= 8 else ch
        block = separable_bn_relu if fullres == "separable" else conv_bn_relu
        self.up2 = block(ch + skip2, c2)
        self.up1 = block(c2 + skip1, c2)
        self.cls = nn.Conv2d(c2, num_classes, 1)

    def forward(self, fused: torch.Tensor, bev: torch.Tensor) -> torch.Tensor:
        s1 = self.skip_full(bev)
        s2 = self.skip_half(s1)
        x = self.attn(self.inp(fused))
        x = self.up2(torch.cat([resize_to(x, s2), s2], 1))
        x = self.up1(torch.cat([resize_to(x, s1), s1], 1))
        return self.cls(x)


class CenterNetHead(nn.Module):
    """Fused per-view features ``[N, Cin, h, w]`` -> dict of heads: ``hm`` (heatmap logits ``[N,1,h,w]``),
    ``off`` ``[N,2,h,w]``, ``wh`` ``[N,2,h,w]``, ``kp`` ``[N,2,h,w]`` and, with ``contact_heatmap``,
    ``kp_hm`` (logits ``[N,1,h,w]``) and ``kp_off`` ``[N,2,h,w]``.

    CenterNet's three heads plus a key-point offset head (as CenterNet's pose variant regresses joints
    from the centre): the offset from the centre cell to the car's ground-contact point, which the
    stationary-vehicle boundary line needs (a box's bottom mid-point is not on the ground under fisheye
    distortion). With ``contact_heatmap`` the pose variant's second half too: a heatmap of the contact
    points themselves and their sub-pixel offset, to which the regressed points snap when decoding
    (:func:`linemark.net.postprocess.snap_contacts`). They share their first 3x3 conv (a third of the
    head cost on CPU) unless ``own_conv``; ``detach`` stops the heatmap's gradients at that own conv's input.
    ``wh``, ``kp`` and the offsets are in units of output-stride pixels (CenterNet convention).
    """

    def __init__(self, cin: int, ch: int, contact_heatmap: bool = False, own_conv: bool = False,
                 detach: bool = False) -> None:
        super().__init__()
        self.detach = bool(detach)
        self.shared = nn.Sequential(nn.Conv2d(cin, ch, 3, padding=1), nn.ReLU(inplace=True))
        self.heatmap = nn.Conv2d(ch, 1, 1)
        self.offset = nn.Conv2d(ch, 2, 1)
        self.wh = nn.Conv2d(ch, 2, 1)
        self.contact = nn.Conv2d(ch, 2, 1)
        nn.init.constant_(self.heatmap.bias, -2.19)  # CenterNet prior ~0.1
        self.kp_heatmap = self.kp_offset = self.kp_conv = None
        if contact_heatmap and own_conv:   # the heatmap's own 3x3 conv (``NetConfig.contact_own_conv``)
            self.kp_conv = nn.Sequential(nn.Conv2d(cin, ch, 3, padding=1), nn.ReLU(inplace=True))
        if contact_heatmap:
            self.kp_heatmap = nn.Conv2d(ch, 1, 1)
            self.kp_offset = nn.Conv2d(ch, 2, 1)
            nn.init.constant_(self.kp_heatmap.bias, -2.19)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        y = self.shared(x)
        out = {"hm": self.heatmap(y), "off": self.offset(y), "wh": self.wh(y), "kp": self.contact(y)}
        if self.kp_heatmap is not None:
            # ``detach`` (NetConfig.contact_detach): the heatmap's conv learns on the features without
            # training them, so the boxes and the segmentation train exactly as without the heatmap
            z = y if self.kp_conv is None else self.kp_conv(x.detach() if self.detach else x)
            out["kp_hm"], out["kp_off"] = self.kp_heatmap(z), self.kp_offset(z)
        return out


class FusedCenterNetHead(nn.Module):
    """Inference form of a trained :class:`CenterNetHead`: the same outputs from fewer, wider convs.

    The 3x3 convs that read the same input (``shared`` and, with ``own_conv``, ``kp_conv``) become one
    conv with their output channels stacked, and every 1x1 output conv becomes one 1x1 conv whose weight
    is block-diagonal (zeros where an output does not read a branch). Exact up to float summation order:
    ``onnxruntime`` runs a handful of wide convs faster than many narrow ones (24 output channels pad to
    32 in its blocked layout; 48 do not pad). Used by :mod:`linemark.net.export` only; not trainable as such.
    """

    def __init__(self, head: CenterNetHead) -> None:
        super().__init__()
        convs = [head.shared[0]] + ([head.kp_conv[0]] if head.kp_conv is not None else [])
        c0 = convs[0]
        self.conv = nn.Conv2d(c0.in_channels, sum(c.out_channels for c in convs), 3, padding=1)
        self.conv.weight.data = torch.cat([c.weight.data for c in convs], 0).clone()
        self.conv.bias.data = torch.cat([c.bias.data for c in convs], 0).clone()
        outs = self._outputs(head)
        n_out = sum(c.out_channels for _, c, _ in outs)
        w = torch.zeros(n_out, self.conv.out_channels, 1, 1)
        b = torch.zeros(n_out)
        self.names, self.splits, r = [], [], 0
        for name, c, start in outs:
            k = c.out_channels
            w[r:r + k, start:start + c.in_channels] = c.weight.data
            b[r:r + k] = c.bias.data
            self.names.append(name)
            self.splits.append(k)
            r += k
        self.out = nn.Conv2d(self.conv.out_channels, n_out, 1)
        self.out.weight.data, self.out.bias.data = w, b

    @staticmethod
    def _outputs(head: CenterNetHead) -> list[tuple[str, nn.Conv2d, int]]:
        """The head's 1x1 output convs: (name, conv, first input channel of the branch it reads), in the fused
        order."""
        outs = [("hm", head.heatmap, 0), ("off", head.offset, 0), ("wh", head.wh, 0), ("kp", head.contact, 0)]
        if head.kp_heatmap is not None:
            z0 = head.shared[0].out_channels if head.kp_conv is not None else 0
            outs += [("kp_hm", head.kp_heatmap, z0), ("kp_off", head.kp_offset, z0)]
        return outs

    @torch.no_grad()
    def unfuse(self, head: CenterNetHead) -> None:
        """The inverse of the fusion: copy this module's weights into the trainable ``head`` (of the graph this
        module was fused from; its modules are overwritten). The off-diagonal blocks of the fused 1x1 weight are
        zero by construction and dropped (``linemark.net.onnx_import`` reads a shipped graph back this way)."""
        convs = [head.shared[0]] + ([head.kp_conv[0]] if head.kp_conv is not None else [])
        c0 = 0
        for c in convs:
            c.weight.copy_(self.conv.weight[c0:c0 + c.out_channels])
            c.bias.copy_(self.conv.bias[c0:c0 + c.out_channels])
            c0 += c.out_channels
        r = 0
        for _, c, start in self._outputs(head):
            k = c.out_channels
            c.weight.copy_(self.out.weight[r:r + k, start:start + c.in_channels])
            c.bias.copy_(self.out.bias[r:r + k])
            r += k

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        y = self.out(F.relu(self.conv(x)))
        return dict(zip(self.names, torch.split(y, self.splits, 1), strict=True))
