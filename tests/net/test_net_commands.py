from __future__ import annotations

import subprocess
import sys

import pytest

from linemark.cli import main


def test_cli_registers_train_and_export_without_torch():
    code = ("import sys; sys.modules['torch'] = None\n"
            "from linemark.cli import COMMANDS, build_parser\n"
            "assert 'train' in COMMANDS and 'export' in COMMANDS\n"
            "build_parser()\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_train_bad_arguments_exit_2(capsys):
    assert main(["train", "--tasks", "seg,depth"]) == 2
    assert "tasks" in capsys.readouterr().err
    assert main(["train", "--config", "huge"]) == 2
    assert "huge" in capsys.readouterr().err
    assert main(["train", "--class-weights", "1,1,1"]) == 2
    assert "class_weights" in capsys.readouterr().err
    assert main(["train", "--class-weights", "1,0,1,1"]) == 2
    assert "class_weights" in capsys.readouterr().err
    assert main(["train", "--box-iou-weight", "-1"]) == 2
    assert "box_iou_weight" in capsys.readouterr().err
    assert main(["train", "--presets", "default,fog"]) == 2
    assert "field 'presets' is 'default,fog'" in capsys.readouterr().err
    assert main(["train", "--presets", "default,default"]) == 2
    assert "presets" in capsys.readouterr().err


def test_export_missing_checkpoint_exits_2(tmp_path, capsys):
    pytest.importorskip("torch")
    assert main(["export", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "nope.pt" in capsys.readouterr().err


def test_export_untrained_nano(tmp_path, capsys):
    pytest.importorskip("torch")
    assert main(["export", "--untrained", "nano", "--out", str(tmp_path / "n.onnx")]) == 0
    assert (tmp_path / "n.onnx").is_file() and (tmp_path / "n.json").is_file()


def test_train_command_round_trips_the_options():
    import argparse
    import shlex
    from dataclasses import asdict

    pytest.importorskip("torch")
    from linemark.commands.generate import parse_size
    from linemark.commands.train import add_parser, command_for, parse_class_weights
    from linemark.net.train import TrainOptions

    opts = TrainOptions(config="small", out="runs/x", minutes=60.0, steps=7500, tasks=("seg", "det"),
                        data_root="runs/small/data", channels_last=True, contact_weight=0.5, contact_heatmap=True,
                        render_size=(1280, 960))
    cmd = command_for(asdict(opts))
    assert "--render-size 1280x960" in cmd
    assert "--render-size" not in command_for({**asdict(opts), "render_size": [640, 480]})   # the default, as JSON stores it
    assert cmd.startswith("linemark train --config small --out runs/x --minutes 60 --steps 7500 --data-seed 1000")
    assert "--tasks" not in cmd and "--batch" not in cmd      # defaults are left out
    assert "--channels-last" in cmd and "--contact-heatmap" in cmd and "#" not in cmd
    args = add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(shlex.split(cmd)[2:])
    back = {k: getattr(args, k) for k in asdict(opts) if hasattr(args, k)}
    back["tasks"] = tuple(back["tasks"].split(","))
    back["presets"] = tuple(back["presets"].split(","))
    back["class_weights"] = parse_class_weights(back["class_weights"])
    back["render_size"] = parse_size(back["render_size"])
    assert back == {k: v for k, v in asdict(opts).items() if k in back}
    # an option without a flag cannot be reproduced by the command: it says so
    assert command_for({**asdict(opts), "log_every": 3}).endswith("# not reproducible: log_every differs from its default")
    seeded = command_for({**asdict(opts), "seed": 3})
    assert "--seed 3" in seeded and "#" not in seeded
    assert "--contact-own-conv" in command_for({**asdict(opts), "contact_own_conv": True})
    assert "--contact-detach" in command_for({**asdict(opts), "contact_detach": True})
    # the segmentation loss and the class weights, as a checkpoint's JSON stores them (a list)
    lov = command_for({**asdict(opts), "seg_loss": "lovasz", "class_weights": [1.0, 1.0, 1.0, 1.0]})
    assert "--seg-loss lovasz --class-weights 1,1,1,1" in lov and "#" not in lov
    # the training mix: left out at the five presets (as JSON stores them, a list), named when it adds one
    assert "--presets" not in command_for({**asdict(opts), "presets": list(opts.presets)})
    mix = command_for({**asdict(opts), "presets": [*opts.presets, "yellow"]})
    assert "--presets default,night,occluded,perpendicular,worn,yellow" in mix and "#" not in mix
    giou = command_for({**asdict(opts), "box_iou_weight": 2.0})
    assert "--box-iou-weight 2" in giou and "#" not in giou
    args = add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(shlex.split(giou)[2:])
    assert args.box_iou_weight == 2.0


def test_train_exports_its_best_checkpoint_when_asked(tmp_path):
    """linemark train --export FILE.onnx: a (tiny) run ends with the ONNX file and its sidecar, whose training
    field records the run's command and checkpoint."""
    import json

    onnx_path = tmp_path / "m.onnx"
    args = ["train", "--config", "nano", "--out", str(tmp_path / "run"), "--steps", "2", "--minutes", "2",
            "--presets", "default", "--seqs-per-preset", "1", "--frames", "2", "--render-size", "256x192",
            "--export", str(onnx_path), "--no-progress"]
    assert main([*args[:-3], "--export", str(tmp_path / "m.txt"), "--no-progress"]) == 2     # not an .onnx path
    assert not (tmp_path / "run").exists()                                                 # refused before any work
    assert main(args) == 0
    side = json.loads(onnx_path.with_suffix(".json").read_text())
    assert onnx_path.stat().st_size > 0 and side["config"]["name"] == "nano"
    assert side["training"]["checkpoint"] in ("best.pt", "final.pt")
    assert "--export" not in side["training"]["command"] and "--config nano" in side["training"]["command"]
