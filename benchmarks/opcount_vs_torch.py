"""The ONNX op counter against torch's FlopCounterMode on the registry configs (prints a Markdown table).

FlopCounterMode runs on the ``meta`` device (no compute); the ONNX graphs are the cached, weight-less
exports of :func:`linemark.profile.graphs.export_config` (the first run exports them, ~1 min for paper).

    python benchmarks/opcount_vs_torch.py
"""

from __future__ import annotations

import torch
from torch.utils.flop_counter import FlopCounterMode

from linemark.net.model import build_model
from linemark.net.registry import REGISTRY, get_config
from linemark.profile.graphs import export_config
from linemark.profile.opcount import count_model


def main() -> None:
    print("| config | ONNX counter GMAC | FlopCounterMode GMAC | difference |\n|---|---|---|---|")
    for name in REGISTRY:
        cfg = get_config(name)
        W, H = cfg.fisheye_size
        bh, bw = cfg.bev_size
        with torch.device("meta"):
            model = build_model(cfg).eval()
            with FlopCounterMode(display=False) as fc:
                model(torch.zeros(4, 3, H, W), torch.zeros(1, 3, bh, bw))
        ref = fc.get_total_flops() / 2
        ours = count_model(export_config(name, progress=False)).total_macs
        print(f"| {name} | {ours / 1e9:.3f} | {ref / 1e9:.3f} | {100 * (ours - ref) / ref:+.2f}% |")


if __name__ == "__main__":
    main()
