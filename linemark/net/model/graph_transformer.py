"""BEV encoder: the graph transformer of paper §3.2.2 (Fig. 4).

The BEV image is cut into patches (4x4 pixels, linear embedding as in Swin) and the patches into
windows of ``window x window`` patches. Each block has two relation modules on a shared LayerNorm:

* **Global Relation (GR)**: each window is one graph node (mean of its patches); a relation matrix
  ``A = softmax(theta(X') phi(X')^T / sqrt(d))`` over the windows updates the nodes as ``A X' W`` and the
  result is broadcast back to every patch of the window.
* **Local Relation (LR)**: each patch inside a window is a node; same update with its own weights.

``X'`` is the input after a 1x1 conv (here a per-patch ``Linear``) that reduces the channels; another
restores them after the update. GR + LR are added (residual), followed by LayerNorm and the Swin MLP.
Hierarchical stages joined by patch merging give features at strides 4, 8, 16 and 32.
Tensors inside are channels-last ``(B, H, W, C)``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class RelationModule(nn.Module):
    """Graph relation + graph convolution over nodes ``(B, N, C)`` -> ``(B, N, C)``."""

    def __init__(self, dim: int, reduced: int) -> None:
        super().__init__()
        self.reduce = nn.Linear(dim, reduced)
        self.theta = nn.Linear(reduced, reduced, bias=False)
        self.phi = nn.Linear(reduced, reduced, bias=False)
        self.weight = nn.Linear(reduced, reduced, bias=False)  # W of A X' W
        self.restore = nn.Linear(reduced, dim)
        self.scale = 1.0 / math.sqrt(reduced)

    def forward(self, nodes: torch.Tensor) -> torch.Tensor:
        x = self.reduce(nodes)
        a = torch.softmax(self.theta(x) @ self.phi(x).transpose(-1, -2) * self.scale, dim=-1)
        return self.restore(self.weight(a @ x))


def _pad_to_windows(x: torch.Tensor, ws: int) -> tuple[torch.Tensor, int, int]:
    """Zero-pad ``(B, H, W, C)`` so H and W are multiples of ``ws``."""
    H, W = int(x.shape[1]), int(x.shape[2])
    ph, pw = (-H) % ws, (-W) % ws
    if ph or pw:
        x = F.pad(x, (0, 0, 0, pw, 0, ph))
    return x, H, W


class GraphTransformerBlock(nn.Module):
    """One block: ``x + GR(LN x) + LR(LN x)``, then ``x + MLP(LN x)``. Input/output ``(B, H, W, C)``."""

    def __init__(self, dim: int, window: int, reduce: int, mlp_ratio: float) -> None:
        super().__init__()
        r = max(4, dim // reduce)
        self.window = window
        self.norm1 = nn.LayerNorm(dim)
        self.global_rel = RelationModule(dim, r)
        self.local_rel = RelationModule(dim, r)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, H, W, C = (int(s) for s in x.shape)
        ws = min(self.window, max(H, W))
        y, _, _ = _pad_to_windows(self.norm1(x), ws)
        Hp, Wp = int(y.shape[1]), int(y.shape[2])
        nh, nw = Hp // ws, Wp // ws
        win = y.reshape(B, nh, ws, nw, ws, C).permute(0, 1, 3, 2, 4, 5)  # (B, nh, nw, ws, ws, C)
        # Local relation: patches of one window are the nodes.
        local = self.local_rel(win.reshape(B * nh * nw, ws * ws, C)).reshape(B, nh, nw, ws, ws, C)
        # Global relation: windows are the nodes (node feature = mean of its patches).
        nodes = win.mean(dim=(3, 4)).reshape(B, nh * nw, C)
        glob = self.global_rel(nodes).reshape(B, nh, nw, 1, 1, C)
        rel = (local + glob).permute(0, 1, 3, 2, 4, 5).reshape(B, Hp, Wp, C)[:, :H, :W, :]
        x = x + rel
        return x + self.mlp(self.norm2(x))


class PatchMerging(nn.Module):
    """Swin patch merging: 2x2 neighbours concatenated, LayerNorm, Linear 4C -> 2C (stride x2)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(4 * dim)
        self.reduction = nn.Linear(4 * dim, 2 * dim, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, _, _ = _pad_to_windows(x, 2)
        x = torch.cat([x[:, 0::2, 0::2], x[:, 1::2, 0::2], x[:, 0::2, 1::2], x[:, 1::2, 1::2]], dim=-1)
        return self.reduction(self.norm(x))


class GraphTransformer(nn.Module):
    """BEV image ``[B, 3, Hb, Wb]`` -> list of 4 features ``[B, dim*2^i, Hb/4/2^i, Wb/4/2^i]`` (channels-first)."""

    def __init__(self, dim: int, depths: tuple[int, ...], window: int = 7, reduce: int = 2,
                 mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.patch_embed = nn.Conv2d(3, dim, 4, 4)
        self.embed_norm = nn.LayerNorm(dim)
        self.stages = nn.ModuleList()
        self.merges = nn.ModuleList()
        self.out_norms = nn.ModuleList()
        self.channels = []
        d = dim
        for i, depth in enumerate(depths):
            self.stages.append(nn.Sequential(*[GraphTransformerBlock(d, window, reduce, mlp_ratio) for _ in range(depth)]))
            self.out_norms.append(nn.LayerNorm(d))
            self.channels.append(d)
            if i < len(depths) - 1:
                self.merges.append(PatchMerging(d))
                d *= 2

    def forward(self, bev: torch.Tensor) -> list[torch.Tensor]:
        x = self.embed_norm(self.patch_embed(bev).permute(0, 2, 3, 1))
        outs = []
        for i, stage in enumerate(self.stages):
            x = stage(x)
            outs.append(self.out_norms[i](x).permute(0, 3, 1, 2).contiguous())
            if i < len(self.merges):
                x = self.merges[i](x)
        return outs
