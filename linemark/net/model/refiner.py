"""The contact key-point refiner: a small CNN that finds a parked car's ground-contact key point in a crop of
the fisheye view at the camera's full resolution (``linemark.net.keypoint_refiner`` runs it, torch-free).

LineMarkNet reads each view at 256x192, one fifth of the 1280x960 camera: one of its pixels is 5 camera
pixels, 0.05-0.2 m on the ground beside the ego, and its contact key points are about 9 camera pixels off
(``docs/evaluation.md``, session 30). The refiner sees the camera's own pixels around that first guess:

    crop (N, 3, S, S) float32 RGB in 0..255 -> (x - 110) / 60
    -> 3x3 conv, stride 2 (16 ch) -> 3x3 conv, stride 2 (24 ch) -> 3x3 conv (w ch)
    -> three 3x3 convs dilated 2, 4, 8 (w ch; the receptive field covers the whole crop) -> 3x3 conv (w ch)
    -> 1x1 conv: one logit per cell of the stride-4 grid (S/4 x S/4)
    -> softmax over the grid -> the expected cell centre (soft-argmax)  = (N, 2) (x, y) crop pixels

The exported graph has a second output, the distribution's spread (:mod:`linemark.net.refiner_spread`, added to
the graph after the export): how uncertain each key point is.

Each conv is followed by batch norm and ReLU. The soft-argmax is differentiable and reads positions
finer than its cells (a weighted mean of cell centres), so the loss is on the point itself.
"""

from __future__ import annotations

import torch
from torch import nn

CROP_PX = 96
"""Side of the square crop (camera pixels), centred on the network's key point."""

INPUT_MEAN = 110.0
INPUT_STD = 60.0


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ContactRefiner(nn.Module):
    """(N, 3, S, S) float32 RGB 0..255 -> (N, 2) float32 the key point (x, y) in crop pixels (0..S; pixel
    centres at k + 0.5). ``width``: channels of the stride-4 layers."""

    def __init__(self, width: int = 48) -> None:
        super().__init__()
        w = int(width)
        self.width = w
        self.body = nn.Sequential(_conv(3, 16, 2), _conv(16, 24, 2), _conv(24, w), _conv(w, w, dilation=2),
                                  _conv(w, w, dilation=4), _conv(w, w, dilation=8), _conv(w, w))
        self.head = nn.Conv2d(w, 1, 1)

    def grid(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, S, S) -> (N, S/4, S/4) the softmax over the grid (rows y, columns x)."""
        h = self.head(self.body((x - INPUT_MEAN) / INPUT_STD))        # (N, 1, S/4, S/4)
        n, _, gh, gw = h.shape
        return torch.softmax(h.reshape(n, gh * gw), dim=1).reshape(n, gh, gw)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.grid(x)
        gh, gw = p.shape[1], p.shape[2]
        cx = (torch.arange(gw, dtype=x.dtype, device=x.device) + 0.5) * (x.shape[3] / gw)
        cy = (torch.arange(gh, dtype=x.dtype, device=x.device) + 0.5) * (x.shape[2] / gh)
        return torch.stack([(p.sum(dim=1) * cx).sum(dim=1), (p.sum(dim=2) * cy).sum(dim=1)], dim=1)
