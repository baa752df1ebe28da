"""Training losses (paper §3.2.3; CenterNet for detection): focal + L1 for the heads, CE + dice for the BEV.

``total = lambda_seg * (CE_w + R) + lambda_det * (focal + L1_off + 0.1 * L1_wh + w_kp * L1_contact
+ focal_kp + L1_kp_off + w_iou * GIoU_box)``, lambdas 1 as in the paper (§4.1.2), ``w_kp`` = :data:`DEFAULT_CONTACT_WEIGHT` unless
given; the last two only for a model with the contact heatmap (CenterNet's pose variant: the joint heatmap's
focal loss and its offset's L1, weights 1 like the centre's); ``GIoU_box`` (``box_iou_weight`` ``w_iou``,
default 0: the shipped recipe) is 1 - generalised IoU (Rezatofighi et al., CVPR 2019) of the box decoded at
each centre cell from its offset and size against the true one, the term TTFNet (Liu et al., AAAI 2020) puts
on CenterNet's boxes: the L1s weigh a pixel the same on every car, the IoU at 0.7 does not. Tasks missing from the outputs contribute nothing (single-task ablations).
``R`` is the soft dice over the line classes (``seg_loss="dice"``, the shipped model's) or the Lovász-softmax
surrogate of their Jaccard index (``seg_loss="lovasz"``, Berman et al., CVPR 2018), which optimises the IoU
that issue 4 scores instead of dice's F1, over the batch's pixels as the metric accumulates them.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

IGNORE = 255  # hidden line pixels (linemark.net.cache.IGNORE): no loss

# Background is ~95 % of BEV pixels; the lines are 1-3 px wide: weight them up.
DEFAULT_CLASS_WEIGHTS = (0.5, 2.0, 2.0, 2.0)
SEG_LOSSES = ("dice", "lovasz")
# The ground-contact key point's L1 (output-stride pixels) beside CenterNet's offset (1) and size (0.1) terms.
DEFAULT_CONTACT_WEIGHT = 0.2


def focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 2.0, beta: float = 4.0,
               ignore: torch.Tensor | None = None) -> torch.Tensor:
    """CenterNet penalty-reduced focal loss; ``logits``/``target`` ``[N, 1, h, w]``, target peaks == 1;
    ``ignore`` (same shape, 1 = ignore) removes pixels from the negative term."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1).float()
    neg = 1.0 - pos
    if ignore is not None:
        neg = neg * (1.0 - ignore)
    pos_loss = torch.log(p) * (1 - p) ** alpha * pos
    neg_loss = torch.log(1 - p) * p ** alpha * (1 - target) ** beta * neg
    num_pos = pos.sum()
    return -(pos_loss.sum() + neg_loss.sum()) / num_pos.clamp(min=1.0)


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean L1 over the masked centre pixels; ``pred``/``target`` ``[N, 2, h, w]``, mask ``[N, 1, h, w]``."""
    m = mask.expand_as(pred)
    return (torch.abs(pred - target) * m).sum() / (m.sum() + 1e-4)


def box_giou_loss(off: torch.Tensor, wh: torch.Tensor, off_t: torch.Tensor, wh_t: torch.Tensor,
                  mask: torch.Tensor) -> torch.Tensor:
    """Mean ``1 - GIoU`` over the masked centre cells of the boxes ``(off +/- wh / 2)`` (each relative to
    its cell, output-stride pixels) against the targets; ``off``/``wh``/``off_t``/``wh_t`` ``[N, 2, h, w]``,
    ``mask`` ``[N, 1, h, w]``. A predicted size below zero counts as zero (as decoding clamps it); 0 with
    no centre in the batch."""
    sel = mask[:, 0] > 0
    if not bool(sel.any()):
        return off.sum() * 0.0
    o, s = off.permute(0, 2, 3, 1)[sel], wh.permute(0, 2, 3, 1)[sel].clamp(min=0.0)   # (K, 2)
    ot, st = off_t.permute(0, 2, 3, 1)[sel], wh_t.permute(0, 2, 3, 1)[sel]
    lo, hi, lot, hit = o - s / 2, o + s / 2, ot - st / 2, ot + st / 2
    inter = (torch.minimum(hi, hit) - torch.maximum(lo, lot)).clamp(min=0.0).prod(1)
    union = s.prod(1) + st.prod(1) - inter
    hull = (torch.maximum(hi, hit) - torch.minimum(lo, lot)).prod(1)
    eps = 1e-6
    giou = inter / (union + eps) - (hull - union) / (hull + eps)
    return (1.0 - giou).mean()


def dice_loss(logits: torch.Tensor, labels: torch.Tensor, classes: tuple[int, ...] = (1, 2, 3)) -> torch.Tensor:
    """1 - mean soft dice over ``classes``; ``logits`` ``[B, C, H, W]``, ``labels`` ``[B, H, W]`` long."""
    prob = torch.softmax(logits, 1)
    keep = (labels != IGNORE).to(prob.dtype)
    losses = []
    for c in classes:
        p = prob[:, c] * keep
        g = (labels == c).float()
        inter = (p * g).sum()
        losses.append(1 - (2 * inter + 1.0) / (p.sum() + g.sum() + 1.0))
    return torch.stack(losses).mean()


def _lovasz_grad(gt_sorted: torch.Tensor) -> torch.Tensor:
    """Gradient of the Lovász extension of the Jaccard loss at the errors' sorted order; ``gt_sorted``
    ``[P]`` float 0/1, the ground truth in that order (Berman et al., Alg. 1)."""
    gts = gt_sorted.sum()
    intersection = gts - gt_sorted.cumsum(0)
    union = gts + (1.0 - gt_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    return torch.cat([jaccard[:1], jaccard[1:] - jaccard[:-1]])


def lovasz_softmax_loss(logits: torch.Tensor, labels: torch.Tensor,
                        classes: tuple[int, ...] = (1, 2, 3)) -> torch.Tensor:
    """Mean Lovász-softmax loss over the ``classes`` present in the batch (a class absent from the labels
    contributes nothing); ``logits`` ``[B, C, H, W]``, ``labels`` ``[B, H, W]`` long, :data:`IGNORE`
    pixels left out. For hard 0/1 probabilities it equals ``1 - IoU`` of each class over the batch."""
    prob = torch.softmax(logits, 1)
    lab = labels.reshape(-1)
    keep = torch.nonzero(lab != IGNORE).squeeze(1)
    lab = lab[keep]
    losses = []
    for c in classes:
        fg = (lab == c).to(prob.dtype)
        if not bool(fg.any()):
            continue
        errors = (fg - prob[:, c].reshape(-1)[keep]).abs()
        # the order carries no gradient: NumPy's argsort is ~10x faster than torch.sort on the CPU here
        perm = torch.from_numpy(np.argsort(-errors.detach().cpu().numpy())).to(errors.device)
        losses.append(torch.dot(errors[perm], _lovasz_grad(fg[perm])))
    if not losses:
        return logits.sum() * 0.0
    return torch.stack(losses).mean()


def linemark_loss(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor],
                  class_weights: tuple[float, ...] = DEFAULT_CLASS_WEIGHTS,
                  lambda_seg: float = 1.0, lambda_det: float = 1.0,
                  contact_weight: float = DEFAULT_CONTACT_WEIGHT,
                  seg_loss: str = "dice", box_iou_weight: float = 0.0) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts (floats, for logging) for the heads present in ``out``; ``seg_loss``
    one of :data:`SEG_LOSSES`, the region term beside the cross-entropy; ``box_iou_weight`` > 0 adds the
    boxes' GIoU term (:func:`box_giou_loss`, part ``giou``)."""
    if seg_loss not in SEG_LOSSES:
        raise ValueError(f"linemark_loss: seg_loss {seg_loss!r} is not one of {', '.join(SEG_LOSSES)}")
    parts: dict[str, torch.Tensor] = {}
    if "seg" in out:
        w = torch.tensor(class_weights, dtype=out["seg"].dtype, device=out["seg"].device)
        parts["ce"] = F.cross_entropy(out["seg"], batch["mask"], weight=w, ignore_index=IGNORE)
        region = dice_loss if seg_loss == "dice" else lovasz_softmax_loss
        parts[seg_loss] = region(out["seg"], batch["mask"])
    if "hm" in out:
        parts["focal"] = focal_loss(out["hm"], batch["hm"], ignore=batch.get("hm_ignore"))
        parts["off"] = masked_l1(out["off"], batch["off"], batch["reg_mask"])
        parts["wh"] = masked_l1(out["wh"], batch["wh"], batch["reg_mask"])
        if box_iou_weight > 0:
            parts["giou"] = box_giou_loss(out["off"], out["wh"], batch["off"], batch["wh"], batch["reg_mask"])
        if "kp" in out and "kp" in batch:
            parts["kp"] = masked_l1(out["kp"], batch["kp"], batch["kp_mask"])
        if "kp_hm" in out and "kp_hm" in batch:
            parts["kp_focal"] = focal_loss(out["kp_hm"], batch["kp_hm"], ignore=batch.get("hm_ignore"))
            parts["kp_off"] = masked_l1(out["kp_off"], batch["kp_off"], batch["kp_reg_mask"])
    total = out[next(iter(out))].new_zeros(())
    if "ce" in parts:
        total = total + lambda_seg * (parts["ce"] + parts[seg_loss])
    if "focal" in parts:
        total = total + lambda_det * (parts["focal"] + parts["off"] + 0.1 * parts["wh"]
                                     + contact_weight * parts.get("kp", 0.0)
                                     + parts.get("kp_focal", 0.0) + parts.get("kp_off", 0.0)
                                     + box_iou_weight * parts.get("giou", 0.0))
    return total, {k: float(v.detach()) for k, v in parts.items()}
