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


def test_export_missing_checkpoint_exits_2(tmp_path, capsys):
    pytest.importorskip("torch")
    assert main(["export", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "nope.pt" in capsys.readouterr().err


def test_export_untrained_nano(tmp_path, capsys):
    pytest.importorskip("torch")
    assert main(["export", "--untrained", "nano", "--out", str(tmp_path / "n.onnx")]) == 0
    assert (tmp_path / "n.onnx").is_file() and (tmp_path / "n.json").is_file()
