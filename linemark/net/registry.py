"""Named LineMarkNet configurations (paper §3.2, §4.1.2) as frozen dataclasses; torch-free.

One code path builds every size: ``paper`` (DLA-34 over 4x1280x960 fisheye views and a Swin-T-sized
graph transformer over a 600x480 BEV; for op counting and timing, not trained here), ``small`` (the
shipped default) and ``nano`` (tests). Sizes follow the project conventions: fisheye ``(W, H)``,
BEV ``(H, W)`` like :class:`~linemark.geometry.bev.BevSpec`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from linemark.errors import ConfigError

FUSIONS = ("copy",)  # the paper's; a geometry-aware (LUT-sampling) variant is not built (docs/network.md)
SEG_FULLRES = ("conv", "separable")
TASKS = ("seg", "det")


@dataclass(frozen=True)
class NetConfig:
    """Hyper-parameters of one LineMarkNet.

    ``dla_channels``/``dla_levels``: the six DLA levels (level 0..5; strides 1, 2, 4, 8, 16, 32 times
    ``stem_stride``); ``stem_kernel``/``stem_stride``: the first conv (7/1 in DLA-34; a stride-2 stem
    keeps the small models within the CPU budget, the encoder output stays at stride 4);
    ``gt_dim``/``gt_depths``: graph-transformer embedding width and blocks per stage (strides 4..32);
    ``gt_reduce``: channel reduction of the 1x1 conv before the relation modules (X -> X');
    ``window``: patches per window side (7 in the paper); ``head_ch``: decoder width;
    ``seg_fullres``: ``"conv"`` (3x3 convs) or ``"separable"`` (depthwise-separable) upsampling stages of
    the segmentation decoder;
    ``contact_heatmap``: a ground-contact key point heatmap and its sub-pixel offset beside the regressed
    key point (CenterNet's pose variant: each box's regressed point snaps to the nearest heatmap peak);
    ``contact_own_conv``: that heatmap and its offset on a 3x3 conv of their own instead of the head's
    shared one (as CenterNet gives every head its own), so that their gradients do not reach the box heads' conv;
    ``fusion``: ``"copy"`` (paper §3.2.2: BEV copied per view, features concatenated; the only one built:
    any other value is refused, so that no config claims a fusion the model does not do); ``tasks``: heads
    to build.
    ``contact_detach``: with ``contact_own_conv``, the heatmap's conv reads the fused features without
    passing its gradients back into them (a stop-gradient), so that the heatmap cannot change what the
    boxes and the segmentation learn;
    ``mean``/``std``: RGB normalisation in [0, 1] units applied by the runtime.
    """

    name: str
    fisheye_size: tuple[int, int]  # (W, H) pixels
    bev_size: tuple[int, int]  # (H, W) pixels
    dla_channels: tuple[int, ...] = (16, 32, 64, 128, 256, 512)
    dla_levels: tuple[int, ...] = (1, 1, 1, 2, 2, 1)
    stem_kernel: int = 7
    stem_stride: int = 1
    gt_dim: int = 96
    gt_depths: tuple[int, ...] = (2, 2, 6, 2)
    gt_reduce: int = 2
    window: int = 7
    mlp_ratio: float = 4.0
    head_ch: int = 64
    seg_fullres: str = "conv"
    contact_heatmap: bool = False
    contact_own_conv: bool = False
    contact_detach: bool = False
    num_classes: int = 4
    fusion: str = "copy"
    tasks: tuple[str, ...] = TASKS
    mean: tuple[float, float, float] = (0.45, 0.45, 0.45)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if len(self.dla_channels) != 6 or len(self.dla_levels) != 6:
            raise ConfigError(f"config '{self.name}': fields 'dla_channels'/'dla_levels' need 6 entries")
        if len(self.gt_depths) != 4:
            raise ConfigError(f"config '{self.name}': field 'gt_depths' needs 4 stages")
        W, H = self.fisheye_size
        m = 32 * self.stem_stride
        if W % m or H % m:
            raise ConfigError(f"config '{self.name}': field 'fisheye_size' {W}x{H} must be multiples of {m}")
        bh, bw = self.bev_size
        if bh % 4 or bw % 4:
            raise ConfigError(f"config '{self.name}': field 'bev_size' {bh}x{bw} must be multiples of 4")
        if self.stem_stride not in (1, 2):
            raise ConfigError(f"config '{self.name}': field 'stem_stride' must be 1 or 2")
        if self.fusion not in FUSIONS:
            raise ConfigError(f"config '{self.name}': field 'fusion' must be one of {FUSIONS}, got {self.fusion!r}")
        if self.seg_fullres not in SEG_FULLRES:
            raise ConfigError(f"config '{self.name}': field 'seg_fullres' must be one of {SEG_FULLRES}, got {self.seg_fullres!r}")
        if self.contact_detach and not (self.contact_heatmap and self.contact_own_conv):
            raise ConfigError(f"config '{self.name}': field 'contact_detach' needs 'contact_heatmap' and 'contact_own_conv'")
        if not self.tasks or any(t not in TASKS for t in self.tasks):
            raise ConfigError(f"config '{self.name}': field 'tasks' must be a non-empty subset of {TASKS}")

    @property
    def det_stride(self) -> int:
        """Output stride of the CenterNet head on the fisheye views."""
        return 4

    def weights_fit(self, other: NetConfig) -> bool:
        """Whether the weights of ``other``'s graph fit this one tensor for tensor: the same config but for the
        name and the fisheye views' input size. Nothing learnt depends on that size (the encoder and the heads
        are convolutions; the graph transformer runs on the BEV, whose size is the same), so a model can be
        fine-tuned at another input size from the other's weights (``linemark train --init``)."""
        return replace(other, name=self.name, fisheye_size=self.fisheye_size) == self

    def with_tasks(self, tasks: tuple[str, ...] | list[str]) -> NetConfig:
        return replace(self, tasks=tuple(tasks))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("extra")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "config") -> NetConfig:
        try:
            kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in cls.__dataclass_fields__}
            return cls(**kw)
        except TypeError as exc:
            raise ConfigError(f"{source}: field 'config' is not a LineMarkNet config ({exc})") from None


REGISTRY: dict[str, NetConfig] = {
    "paper": NetConfig(
        name="paper", fisheye_size=(1280, 960), bev_size=(600, 480),
        dla_channels=(16, 32, 64, 128, 256, 512), dla_levels=(1, 1, 1, 2, 2, 1),
        gt_dim=96, gt_depths=(2, 2, 6, 2), head_ch=64,
    ),
    "small": NetConfig(
        name="small", fisheye_size=(256, 192), bev_size=(240, 192),
        dla_channels=(16, 16, 24, 48, 96, 144), dla_levels=(0, 1, 1, 2, 2, 1), stem_kernel=3, stem_stride=2,
        gt_dim=32, gt_depths=(1, 1, 2, 1), head_ch=24,
    ),
    # experiment (session 30): `small` reading the fisheye views at twice the size per side (512x384, the
    # cameras' 1280x960 / 2.5): the key points come from the views, and at 256x192 one view pixel is 5 camera
    # pixels; fine-tuned from the shipped `small` (same weights: NetConfig.weights_fit)
    "small-hr": NetConfig(
        name="small-hr", fisheye_size=(512, 384), bev_size=(240, 192),
        dla_channels=(16, 16, 24, 48, 96, 144), dla_levels=(0, 1, 1, 2, 2, 1), stem_kernel=3, stem_stride=2,
        gt_dim=32, gt_depths=(1, 1, 2, 1), head_ch=24,
    ),
    # experiment (session 7): `small` with a finer network BEV, 0.05 instead of 0.075 m/px (the pipeline's
    # 18 m x 14.4 m at 360x288), to test whether the BEV resolution limits the thin lines' IoU; not shipped
    "small-fine": NetConfig(
        name="small-fine", fisheye_size=(256, 192), bev_size=(360, 288),
        dla_channels=(16, 16, 24, 48, 96, 144), dla_levels=(0, 1, 1, 2, 2, 1), stem_kernel=3, stem_stride=2,
        gt_dim=32, gt_depths=(1, 1, 2, 1), head_ch=24,
    ),
    "nano": NetConfig(
        name="nano", fisheye_size=(128, 96), bev_size=(120, 96),
        dla_channels=(4, 8, 8, 16, 24, 32), dla_levels=(1, 1, 1, 1, 1, 1), stem_kernel=3, stem_stride=1,
        gt_dim=16, gt_depths=(1, 1, 1, 1), mlp_ratio=2.0, head_ch=8,
    ),
}


def get_config(name: str) -> NetConfig:
    """The registry entry ``name``; :class:`ConfigError` naming the choices otherwise."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ConfigError(f"unknown network config {name!r}; choose one of {', '.join(REGISTRY)}") from None
