from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from linemark.net.dataset import LineMarkDataset, collate  # noqa: E402
from linemark.net.losses import dice_loss, focal_loss, linemark_loss  # noqa: E402
from linemark.net.registry import get_config  # noqa: E402
from linemark.net.train import TrainOptions, _lr_at, fit  # noqa: E402


def test_dataset_sample_layout(fake_cache):
    cfg = get_config("nano")
    ds = LineMarkDataset([fake_cache], cfg, augment=True, seed=0)
    b = collate([ds[0], ds[1]])
    W, H = cfg.fisheye_size
    assert b["fisheye"].shape == (8, 3, H, W) and b["bev"].shape == (2, 3, *cfg.bev_size)
    assert b["mask"].shape == (2, *cfg.bev_size) and b["mask"].dtype == torch.int64
    assert b["hm"].shape == (8, 1, H // 4, W // 4) and b["reg_mask"].sum() == 8  # one car per view
    assert b["kp"].shape == (8, 2, H // 4, W // 4) and b["kp_mask"].sum() == 6  # rear views: no key point


def test_losses_prefer_the_truth():
    t = torch.zeros(1, 1, 8, 8)
    t[0, 0, 4, 4] = 1
    good, bad = torch.full_like(t, -6.0), torch.full_like(t, -6.0)
    good[0, 0, 4, 4] = 6.0
    bad[0, 0, 1, 1] = 6.0
    assert focal_loss(good, t) < focal_loss(bad, t)
    lab = torch.zeros(1, 8, 8, dtype=torch.long)
    lab[0, :, 3] = 1
    perfect = torch.nn.functional.one_hot(lab, 4).permute(0, 3, 1, 2).float() * 20
    assert dice_loss(perfect, lab, (1,)) < 0.05 < dice_loss(-perfect, lab, (1,))


def test_lovasz_softmax_is_one_minus_iou_for_hard_predictions():
    from linemark.net.losses import lovasz_softmax_loss

    lab = torch.zeros(1, 8, 8, dtype=torch.long)
    lab[0, :, 3] = 1                        # 8 parking pixels
    pred = lab.clone()
    pred[0, :4, 4] = 1                      # 4 more painted beside them: IoU 8 / 12
    logits = torch.nn.functional.one_hot(pred, 4).permute(0, 3, 1, 2).float() * 50
    assert float(lovasz_softmax_loss(logits, lab, (1,))) == pytest.approx(1 - 8 / 12, abs=1e-4)
    perfect = torch.nn.functional.one_hot(lab, 4).permute(0, 3, 1, 2).float() * 50
    assert float(lovasz_softmax_loss(perfect, lab)) == pytest.approx(0.0, abs=1e-4)   # lane, median absent
    lab_hidden = lab.clone()
    lab_hidden[0, :4, 4] = 255              # the over-paint lies on hidden paint: not counted
    assert float(lovasz_softmax_loss(logits, lab_hidden, (1,))) == pytest.approx(0.0, abs=1e-4)
    assert float(lovasz_softmax_loss(logits, torch.zeros_like(lab), (1,))) == 0.0   # no class present


def test_lovasz_gradient_moves_the_over_paint_towards_background():
    from linemark.net.losses import linemark_loss

    lab = torch.zeros(1, 8, 8, dtype=torch.long)
    lab[0, :, 3] = 1
    logits = torch.zeros(1, 4, 8, 8, requires_grad=True)
    loss, parts = linemark_loss({"seg": logits}, {"mask": lab}, seg_loss="lovasz", class_weights=(1, 1, 1, 1))
    assert set(parts) == {"ce", "lovasz"}
    loss.backward()
    g = logits.grad[0, 1]                   # d loss / d parking logit
    assert float(g[:, 3].mean()) < 0 < float(g[:, 5].mean())
    with pytest.raises(ValueError, match="seg_loss"):
        linemark_loss({"seg": logits}, {"mask": lab}, seg_loss="focal")


def test_single_task_loss_has_only_its_parts(fake_cache):
    cfg = get_config("nano")
    b = collate([LineMarkDataset([fake_cache], cfg)[0]])
    out = {"seg": torch.zeros(1, 4, *cfg.bev_size, requires_grad=True)}
    loss, parts = linemark_loss(out, b)
    assert set(parts) == {"ce", "dice"} and loss.requires_grad


def test_contact_weight_scales_only_the_key_point_term():
    h = w = 4
    hm = torch.zeros(1, 1, h, w)
    hm[0, 0, 1, 2] = 1.0
    reg = hm.clone()
    batch = {"hm": hm, "off": torch.zeros(1, 2, h, w), "wh": torch.zeros(1, 2, h, w), "reg_mask": reg,
             "kp": torch.zeros(1, 2, h, w), "kp_mask": reg}
    out = {"hm": torch.zeros(1, 1, h, w), "off": torch.zeros(1, 2, h, w), "wh": torch.zeros(1, 2, h, w),
           "kp": torch.full((1, 2, h, w), 3.0)}          # the key point 3 cells off on both axes
    t02, parts = linemark_loss(out, batch)
    t1, parts1 = linemark_loss(out, batch, contact_weight=1.0)
    assert parts["kp"] == pytest.approx(3.0, rel=1e-3) and parts == parts1
    assert float(t1 - t02) == pytest.approx(0.8 * parts["kp"], rel=1e-4)
    t0, _ = linemark_loss(out, batch, contact_weight=0.0)
    assert float(t02 - t0) == pytest.approx(0.2 * parts["kp"], rel=1e-4)


def test_hidden_paint_is_ignored_by_the_losses():
    lab = torch.zeros(1, 8, 8, dtype=torch.long)
    lab[0, :, 3] = 1
    logits = torch.nn.functional.one_hot(lab, 4).permute(0, 3, 1, 2).float() * 20
    lab2 = lab.clone()
    lab2[0, :, 5] = 255                     # hidden paint where the prediction says background
    b = {"mask": lab2}
    _, parts = linemark_loss({"seg": logits}, b)
    assert parts["ce"] < 1e-3 and parts["dice"] < 0.5


def test_step_budget_stops_at_steps(fake_cache, tmp_path):
    cfg = get_config("nano")
    tr = LineMarkDataset([fake_cache], cfg, augment=False)
    opts = TrainOptions(config="nano", out=str(tmp_path / "run"), minutes=5, steps=4, log_every=2)
    fit(opts, cfg, tr, LineMarkDataset([fake_cache], cfg), progress=False)
    state = torch.load(tmp_path / "run" / "ckpt" / "last.pt", weights_only=False)["state"]
    assert state["step"] == 4 and (tmp_path / "run" / "ckpt" / "final.pt").is_file()


def test_channels_last_is_the_same_model_and_trains(fake_cache, tmp_path):
    from linemark.net.dataset import collate
    from linemark.net.losses import linemark_loss
    from linemark.net.model import build_model
    from linemark.net.train import model_inputs

    cfg = get_config("nano")
    ds = LineMarkDataset([fake_cache], cfg, augment=False)
    batch = collate([ds[0], ds[1]])
    torch.manual_seed(0)
    plain = build_model(cfg)
    nhwc = build_model(cfg)
    nhwc.load_state_dict(plain.state_dict())
    nhwc = nhwc.to(memory_format=torch.channels_last)
    plain.eval(), nhwc.eval()        # no random layers in the comparison (dropout / drop-path), fixed norms
    fi, be = model_inputs(batch, channels_last=True)
    assert fi.is_contiguous(memory_format=torch.channels_last) and torch.equal(fi, batch["fisheye"])
    losses = []
    for m, inputs in ((plain, model_inputs(batch)), (nhwc, (fi, be))):
        loss, _ = linemark_loss(m(*inputs), batch)
        loss.backward()
        losses.append(float(loss))
    assert losses[1] == pytest.approx(losses[0], rel=1e-4)
    g0 = torch.cat([p.grad.flatten() for p in plain.parameters()])
    g1 = torch.cat([p.grad.flatten() for p in nhwc.parameters()])
    assert torch.allclose(g0, g1, rtol=1e-3, atol=1e-5)
    opts = TrainOptions(config="nano", out=str(tmp_path / "run"), minutes=5, steps=3, log_every=1, channels_last=True)
    fit(opts, cfg, ds, LineMarkDataset([fake_cache], cfg), progress=False)
    assert torch.load(tmp_path / "run" / "ckpt" / "final.pt", weights_only=False)["state"]["step"] == 3


def test_lr_schedule_warms_up_and_decays():
    assert _lr_at(0.0, 1.0) < _lr_at(0.03, 1.0) == pytest.approx(1.0)
    assert _lr_at(0.5, 1.0) > _lr_at(0.99, 1.0) > 0


@pytest.mark.slow
def test_fit_learns_checkpoints_and_resumes(fake_cache, tmp_path):
    cfg = get_config("nano")
    tr = LineMarkDataset([fake_cache], cfg, augment=False)
    va = LineMarkDataset([fake_cache], cfg)
    # a step budget, not a wall-clock one: the test must not depend on how busy the machine is
    opts = TrainOptions(config="nano", out=str(tmp_path / "run"), minutes=10, steps=60, log_every=5, lr=3e-3)
    fit(opts, cfg, tr, va, progress=False)
    ck = tmp_path / "run" / "ckpt"
    assert (ck / "last.pt").is_file() and (ck / "best.pt").is_file() and (ck / "epoch_001.pt").is_file()
    log = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    losses = [x["loss"] for x in log if x["event"] == "train"]
    assert len(losses) >= 2 and losses[-1] < losses[0]
    step1 = torch.load(ck / "last.pt", weights_only=False)["state"]["step"]
    assert step1 == 60
    fit(TrainOptions(config="nano", out=str(tmp_path / "run"), minutes=10, steps=80, log_every=5), cfg, tr, va,
        progress=False)                                   # resumes from last.pt and runs to the new budget
    state = torch.load(ck / "last.pt", weights_only=False)["state"]
    assert state["step"] == 80 and state["elapsed_s"] > 0


def test_schedule_follows_the_clock_when_the_cap_comes_first():
    # a step budget the wall-clock cap cuts short still ends annealed: lr = f(max(step/steps, elapsed/budget))
    from linemark.net.train import schedule_frac

    assert schedule_frac(100, 1000, 60.0, 600.0) == pytest.approx(0.1)     # on schedule: the steps lead
    assert schedule_frac(100, 1000, 540.0, 600.0) == pytest.approx(0.9)    # slow machine: the clock leads
    assert schedule_frac(10, 0, 300.0, 600.0) == pytest.approx(0.5)        # no step budget: the clock
    assert schedule_frac(2000, 1000, 1.0, 600.0) == 1.0
    assert _lr_at(schedule_frac(100, 1000, 599.0, 600.0), 1.0) < 0.03      # annealed at the cap


def test_contact_heatmap_model_learns_its_heatmap(fake_cache, tmp_path):
    from dataclasses import replace

    from linemark.net.model import build_model

    cfg = replace(get_config("nano"), contact_heatmap=True)
    b = collate([LineMarkDataset([fake_cache], cfg)[k] for k in range(2)])
    assert b["kp_hm"].shape == b["hm"].shape and b["kp_off"].shape == b["off"].shape
    assert b["kp_hm"].max() == 1.0       # the fake boxes carry contact points
    torch.manual_seed(0)
    model = build_model(cfg)
    _, parts = linemark_loss(model(b["fisheye"], b["bev"]), b)
    assert {"kp_focal", "kp_off"} <= set(parts)
    # without the head the same batch has no such terms
    _, parts0 = linemark_loss(build_model(get_config("nano"))(b["fisheye"], b["bev"]), b)
    assert "kp_focal" not in parts0
    opts = TrainOptions(config="nano", out=str(tmp_path / "run"), minutes=5, steps=3, log_every=1,
                        contact_heatmap=True)
    fit(opts, cfg, LineMarkDataset([fake_cache], cfg), LineMarkDataset([fake_cache], cfg), progress=False)
    ck = torch.load(tmp_path / "run" / "ckpt" / "last.pt", weights_only=False)
    assert ck["config"]["contact_heatmap"] is True and "det_head.kp_heatmap.weight" in ck["model"]


def test_detached_contact_heatmap_trains_only_its_own_conv(fake_cache):
    # contact_detach: the heatmap's loss reaches its own conv and 1x1 heads, and nothing before them
    from dataclasses import replace

    from linemark.errors import ConfigError
    from linemark.net.model import build_model

    with pytest.raises(ConfigError, match="contact_detach"):
        replace(get_config("nano"), contact_heatmap=True, contact_detach=True)    # needs its own conv
    for detach in (False, True):
        cfg = replace(get_config("nano"), contact_heatmap=True, contact_own_conv=True, contact_detach=detach)
        b = collate([LineMarkDataset([fake_cache], cfg)[k] for k in range(2)])
        torch.manual_seed(0)
        model = build_model(cfg)
        out = model(b["fisheye"], b["bev"])
        only_kp = {k: v for k, v in out.items() if k in ("kp_hm", "kp_off")}
        (focal_loss(only_kp["kp_hm"], b["kp_hm"]) + only_kp["kp_off"].abs().mean()).backward()
        reached = {n.split(".")[0] for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
        heads = {n.split(".")[0] for n, p in model.det_head.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
        assert heads == {"kp_conv", "kp_heatmap", "kp_offset"}
        assert reached == ({"det_head"} if detach else {"det_head", "sv_encoder", "bev_encoder", "bev_up"})


def _one_box_batch(off_t, wh_t, off_p, wh_p, h=6, w=6):
    reg = torch.zeros(1, 1, h, w)
    reg[0, 0, 2, 3] = 1.0
    def field(v):
        f = torch.zeros(1, 2, h, w)
        f[0, :, 2, 3] = torch.tensor(v, dtype=torch.float32)
        return f
    return field(off_p), field(wh_p), field(off_t), field(wh_t), reg


def test_box_giou_loss_is_one_minus_iou_for_nested_and_a_hull_term_for_disjoint_boxes():
    from linemark.net.losses import box_giou_loss
    # a 4x4 box against its 2x4 left half: IoU 0.5, the hull is the larger box itself
    op, sp, ot, st, reg = _one_box_batch((0.5, 0.5), (4.0, 4.0), (-0.5, 0.5), (2.0, 4.0))
    assert float(box_giou_loss(op, sp, ot, st, reg)) == pytest.approx(0.5, abs=1e-5)
    op, sp, ot, st, reg = _one_box_batch((0.5, 0.5), (4.0, 4.0), (0.5, 0.5), (4.0, 4.0))
    assert float(box_giou_loss(op, sp, ot, st, reg)) == pytest.approx(0.0, abs=1e-5)
    # two 1x1 boxes 2 apart on x: IoU 0, union 2, hull 3x1 -> GIoU = -1/3, loss 4/3
    op, sp, ot, st, reg = _one_box_batch((0.0, 0.0), (1.0, 1.0), (2.0, 0.0), (1.0, 1.0))
    assert float(box_giou_loss(op, sp, ot, st, reg)) == pytest.approx(4 / 3, abs=1e-4)
    # no centre in the batch: zero, and still differentiable
    z = box_giou_loss(op.requires_grad_(), sp, ot, st, torch.zeros_like(reg))
    z.backward()
    assert float(z) == 0.0


def test_box_giou_gradient_grows_a_too_small_box():
    from linemark.net.losses import box_giou_loss
    op, sp, ot, st, reg = _one_box_batch((0.0, 0.0), (4.0, 4.0), (0.0, 0.0), (2.0, 3.0))
    sp.requires_grad_()
    box_giou_loss(op, sp, ot, st, reg).backward()
    g = sp.grad[0, :, 2, 3]
    assert bool((g < 0).all())   # descending the loss widens both sides
    assert float(sp.grad.abs().sum() - g.abs().sum()) == 0.0   # only the centre cell trains


def test_box_iou_weight_adds_the_giou_part_only_when_asked():
    op, sp, ot, st, reg = _one_box_batch((0.5, 0.5), (4.0, 4.0), (-0.5, 0.5), (2.0, 4.0))
    batch = {"hm": reg.clone(), "off": ot, "wh": st, "reg_mask": reg}
    out = {"hm": torch.zeros_like(reg), "off": op, "wh": sp}
    t0, p0 = linemark_loss(out, batch)
    t2, p2 = linemark_loss(out, batch, box_iou_weight=2.0)
    assert "giou" not in p0 and p2["giou"] == pytest.approx(0.5, abs=1e-5)
    assert float(t2 - t0) == pytest.approx(1.0, abs=1e-4)


def test_a_run_can_start_from_another_run_s_weights(fake_cache, tmp_path):
    from linemark.errors import ConfigError
    from linemark.net.train import _init_weights

    cfg = get_config("nano")
    tr, va = LineMarkDataset([fake_cache], cfg, augment=False), LineMarkDataset([fake_cache], cfg)
    fit(TrainOptions(config="nano", out=str(tmp_path / "a"), minutes=5, steps=3, log_every=1), cfg, tr, va,
        progress=False)
    src = tmp_path / "a" / "ckpt" / "final.pt"
    weights = torch.load(src, weights_only=False)["model"]
    got, folded = _init_weights(str(src), cfg)
    assert all(torch.equal(weights[k], v) for k, v in got.items()) and not folded
    # a fine-tune: the weights of the source, a fresh optimiser and step count; zero steps leave them as they were
    opts = TrainOptions(config="nano", out=str(tmp_path / "b"), minutes=5, steps=2, log_every=1, init=str(src), lr=0.0)
    fit(opts, cfg, tr, va, progress=False)
    ck = torch.load(tmp_path / "b" / "ckpt" / "final.pt", weights_only=False)
    assert ck["state"]["step"] == 2 and ck["options"]["init"] == str(src)
    moved = max(float((ck["model"][k].float() - weights[k].float()).abs().max()) for k in weights if weights[k].is_floating_point()
                and "running" not in k)
    assert moved < 1e-6          # (lr 0: only the norms' running statistics may move)
    # bad sources name the file and the field
    with pytest.raises(ConfigError, match=r"missing.pt: field 'init'"):
        _init_weights(str(tmp_path / "missing.pt"), cfg)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match=r"junk.pt: field 'init': not a readable checkpoint"):
        _init_weights(str(tmp_path / "junk.pt"), cfg)
    with pytest.raises(ConfigError, match=r"final.pt: field 'config'"):
        _init_weights(str(src), get_config("small"))


def test_the_train_command_names_its_init(tmp_path):
    from linemark.commands.train import command_for

    cmd = command_for({"config": "small", "out": "runs/x", "minutes": 60.0, "data_seed": 1000, "init": "runs/a/ckpt/best.pt"})
    assert "--init runs/a/ckpt/best.pt" in cmd
    assert "--init" not in command_for({"config": "small", "out": "runs/x", "minutes": 60.0, "data_seed": 1000, "init": None})


def test_a_bad_init_fails_before_any_data_are_made(tmp_path, capsys):
    from linemark.cli import main

    rc = main(["train", "--config", "nano", "--out", str(tmp_path / "run"), "--init", str(tmp_path / "none.pt"),
               "--no-progress"])
    assert rc == 2 and "none.pt: field 'init'" in capsys.readouterr().err
    assert not (tmp_path / "run" / "data").exists()
