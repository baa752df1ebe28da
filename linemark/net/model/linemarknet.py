"""LineMarkNet (paper §3.2, Fig. 3): surround-view DLA encoder + BEV graph transformer, fused, two decoders.

Fusion (paper §3.2.2, ``fusion="copy"``): the BEV is shared by the four views (the paper copies the BEV
image four times to match the batch of views). For the detection head each view's stride-4 features are
concatenated with the BEV features resized to the view's feature grid; for the segmentation head the BEV
features are concatenated with the views' features resized to the BEV grid and averaged over the four
copies (the average of the four concatenations, computed once).

Inputs: ``fisheye [B*4, 3, Hs, Ws]`` (views in CAMERA_ORDER, frame-major) and ``bev [B, 3, Hb, Wb]``,
both normalised RGB. Outputs (dict): ``seg`` logits ``[B, C, Hb, Wb]``; ``hm`` heatmap logits, ``off``,
``wh`` ``[B*4, *, Hs/4, Ws/4]``. Heads not in ``config.tasks`` are absent.
"""

from __future__ import annotations

import torch
from torch import nn

from linemark.errors import ConfigError
from linemark.net.model.decoders import CenterNetHead, SegmentationDecoder
from linemark.net.model.dla import IDAUp, SurroundViewEncoder, resize_to
from linemark.net.model.graph_transformer import GraphTransformer
from linemark.net.registry import NetConfig

NUM_VIEWS = 4


class LineMarkNet(nn.Module):
    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        if config.fusion != "copy":
            raise ConfigError(f"config '{config.name}': fusion {config.fusion!r} is not implemented (use 'copy')")
        self.config = config
        self.sv_encoder = SurroundViewEncoder(config.dla_channels, config.dla_levels,
                                              config.stem_kernel, config.stem_stride)
        self.bev_encoder = GraphTransformer(config.gt_dim, config.gt_depths, config.window, config.gt_reduce,
                                            config.mlp_ratio)
        bev_ch = self.bev_encoder.channels
        self.bev_up = IDAUp(bev_ch[0], list(bev_ch))
        cs, cb = self.sv_encoder.out_channels, bev_ch[0]
        self.seg_head = SegmentationDecoder(cs + cb, config.head_ch, config.num_classes,
                                                                  config.seg_fullres) if "seg" in config.tasks else None
        self.det_head = CenterNetHead(cs + cb, config.head_ch, config.contact_heatmap,
                                      config.contact_own_conv, config.contact_detach) if "det" in config.tasks else None

    def forward(self, fisheye: torch.Tensor, bev: torch.Tensor) -> dict[str, torch.Tensor]:
        B = int(bev.shape[0])
        fs = self.sv_encoder(fisheye)  # [B*4, Cs, hs, ws]
        levels = self.bev_encoder(bev)
        self.bev_up(levels, 0, len(levels))
        fb = levels[-1]  # [B, Cb, hb, wb] at stride 4
        out: dict[str, torch.Tensor] = {}
        if self.seg_head is not None:
            fs_on_bev = resize_to(fs, fb).reshape(B, NUM_VIEWS, fs.shape[1], fb.shape[2], fb.shape[3]).mean(1)
            out["seg"] = self.seg_head(torch.cat([fb, fs_on_bev], 1), bev)
        if self.det_head is not None:
            fb_on_views = resize_to(fb, fs).repeat_interleave(NUM_VIEWS, dim=0)
            out.update(self.det_head(torch.cat([fs, fb_on_views], 1)))
        return out


def build_model(config: NetConfig) -> LineMarkNet:
    return LineMarkNet(config)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
