"""Sequence plans (``linemark generate --plan``): loading and checking, and rendering only what is missing."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from linemark.cli import main
from linemark.data.sequence import Sequence
from linemark.errors import ConfigError
from linemark.scale.plan import builtin_plans, load_plan, parse_plan

TINY = """description = "two tiny lots"
[defaults]
frames = 3
size = "128x96"
bev = "240x192"

[[sequence]]
name = "a"
preset = "default"
seed = 5

[[sequence]]
name = "b"
preset = "night"
seed = 6
frames = 2
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "plan.toml"
    p.write_text(text)
    return p


def test_builtin_plans_hold_the_documented_seeds():
    assert {"heldout", "tuning"} <= set(builtin_plans())
    held = {s.name: (s.preset, s.seed, s.frames, s.image_size) for s in load_plan("heldout").sequences}
    assert held["default"] == ("default", 950000, 400, (1280, 960))
    assert held["occluded"] == ("occluded", 950100, 400, (1280, 960))
    assert held["default_b"][:2] == ("default", 950003)
    assert len(held) == 6
    tune = load_plan("tuning").sequences
    assert [s.seed for s in tune] == [971000, 971001, 971002, 971003, 971100, 971101, 971300, 971400, 971500]
    assert all(s.name == f"{s.preset}_{s.seed}" for s in tune)
    # (session 31's two: the presets the seven turning lots lack, 300 frames each)
    assert [(s.preset, s.frames) for s in tune[-2:]] == [("perpendicular", 300), ("worn", 300)]
    # no seed is in both: the choices are made on data the figures are not measured on
    assert not {s.seed for s in tune} & {s[1] for s in held.values()}


def test_defaults_fill_and_entries_override(tmp_path):
    plan = load_plan(str(_write(tmp_path, TINY)))
    a, b = plan.sequences
    assert (a.name, a.preset, a.seed, a.frames, a.image_size, a.bev_shape) == ("a", "default", 5, 3, (128, 96), (240, 192))
    assert (b.preset, b.frames) == ("night", 2)
    assert plan.description == "two tiny lots"


@pytest.mark.parametrize("doc, message", [
    ({"sequence": [{"name": "a", "preset": "default", "seed": "x", "frames": 3, "size": "8x6"}]},
     "p.toml: sequence[0].seed: expected an integer >= 0, got 'x'"),
    ({"sequence": [{"name": "a", "preset": "default", "seed": 1, "frames": 0, "size": "8x6"}]},
     "p.toml: sequence[0].frames: expected an integer >= 1"),
    ({"sequence": [{"name": "a", "preset": "nope", "seed": 1, "frames": 3, "size": "8x6"}]},
     "p.toml: sequence[0].preset: unknown preset 'nope'"),
    ({"sequence": [{"name": "a", "preset": "default", "seed": 1, "frames": 3, "size": "eightxsix"}]},
     "p.toml: sequence[0].size: expected WIDTHxHEIGHT"),
    ({"sequence": [{"name": "a", "preset": "default", "seed": 1, "frames": 3}]},
     "p.toml: sequence[0].size: missing"),
    ({"sequence": [{"name": "../up", "preset": "default", "seed": 1, "frames": 3, "size": "8x6"}]},
     "p.toml: sequence[0].name: expected a folder name"),
    ({"defaults": {"frames": 3, "size": "8x6", "preset": "default", "seed": 1},
      "sequence": [{"name": "a"}, {"name": "a"}]}, "p.toml: sequence[1].name: 'a' appears twice"),
    ({"sequence": [{"name": "a", "preset": "default", "seed": 1, "frames": 3, "size": "8x6", "sead": 2}]},
     "p.toml: sequence[0].sead: unknown field"),
    ({"defaults": {"name": "a"}, "sequence": [{"name": "a"}]}, "p.toml: defaults.name: unknown field"),
    ({"sequences": []}, "p.toml: unknown top-level field 'sequences'"),
    ({"sequence": []}, "p.toml: sequence: expected at least one"),
])
def test_bad_fields_are_named(doc, message):
    with pytest.raises(ConfigError) as e:
        parse_plan(doc, "p.toml")
    assert str(e.value).startswith(message)


def test_unreadable_or_unknown_plan(tmp_path):
    with pytest.raises(ConfigError, match="neither a file nor a built-in plan"):
        load_plan(str(tmp_path / "missing.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("[[sequence]\nname = 1")
    with pytest.raises(ConfigError, match="bad.toml: not a valid TOML file"):
        load_plan(str(bad))


def test_generate_plan_renders_the_missing_and_skips_the_current(tmp_path, capsys):
    plan = _write(tmp_path, TINY)
    root = tmp_path / "out"
    assert main(["generate", "--plan", str(plan), str(root), "--quiet"]) == 0
    assert "0 sequence(s) up to date, 2 rendered" in capsys.readouterr().out
    a, b = Sequence.open(root / "a"), Sequence.open(root / "b")
    assert (len(a), len(b)) == (3, 2)
    assert json.loads((root / "b" / "sequence.json").read_text())["meta"]["preset"] == "night"
    stamp = (root / "a" / "sequence.json").stat().st_mtime_ns

    # the same plan again renders nothing; an unfinished sequence (an interrupted render) is rendered again,
    # alone and without --force, and so is a removed one
    head = json.loads((root / "b" / "sequence.json").read_text())
    (root / "b" / "sequence.json").write_text(json.dumps({**head, "complete": False}))
    assert main(["generate", "--plan", str(plan), str(root), "--dry-run"]) == 0
    assert f"unfinished   {root / 'b'}" in capsys.readouterr().out
    assert main(["generate", "--plan", str(plan), str(root), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "1 sequence(s) up to date, 1 rendered" in out and f"up to date: {root / 'a'}" in out
    assert (root / "a" / "sequence.json").stat().st_mtime_ns == stamp
    assert len(Sequence.open(root / "b")) == 2
    shutil.rmtree(root / "b")
    assert main(["generate", "--plan", str(plan), str(root), "--quiet"]) == 0
    assert "1 sequence(s) up to date, 1 rendered" in capsys.readouterr().out

    assert main(["generate", "--plan", str(plan), str(root), "--dry-run"]) == 0
    assert "2 of 2 sequence(s) up to date, 0 to render" in capsys.readouterr().out


def test_generate_plan_refuses_a_folder_of_another_sequence(tmp_path, capsys):
    root = tmp_path / "out"
    other = _write(tmp_path, TINY.replace("seed = 5", "seed = 7"))
    assert main(["generate", "--plan", str(other), str(root), "--quiet"]) == 0
    before = (root / "a" / "sequence.json").read_bytes()
    capsys.readouterr()
    plan = tmp_path / "plan2.toml"
    plan.write_text(TINY)
    assert main(["generate", "--plan", str(plan), str(root), "--dry-run"]) == 0
    assert "differs" in capsys.readouterr().out
    # without --force the shard of 'a' fails and 'a' is left as it was; 'b' is current and skipped
    assert main(["generate", "--plan", str(plan), str(root), "--quiet"]) != 0
    assert (root / "a" / "sequence.json").read_bytes() == before
    assert main(["generate", "--plan", str(plan), str(root), "--quiet", "--force"]) == 0
    assert json.loads((root / "a" / "sequence.json").read_text())["meta"]["seed"] == 5


def test_plan_refuses_the_options_it_sets(tmp_path, capsys):
    plan = _write(tmp_path, TINY)
    assert main(["generate", "--plan", str(plan), str(tmp_path / "o"), "--seed", "3"]) == 2
    assert "drop --seed" in capsys.readouterr().err
    assert main(["generate", str(tmp_path / "o"), "--dry-run"]) == 2
    assert "--dry-run: only with --plan" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
