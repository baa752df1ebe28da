from __future__ import annotations

import pytest

from linemark.net import data_plan
from linemark.net.data_plan import PRESET_NAMES, TEST_SEED_BASE, DataPlan

# (test_plan is not imported by name: pytest would collect it as a test)


def test_a_subset_of_presets_tests_on_the_same_seeds_as_the_whole_set():
    whole = {s.name: s for s in data_plan.test_plan()}
    sub = data_plan.test_plan(("occluded", "default"), seqs=2)
    assert [s.seed for s in sub] == [TEST_SEED_BASE + 200, TEST_SEED_BASE + 201, TEST_SEED_BASE, TEST_SEED_BASE + 1]
    for s in sub:
        assert whole[s.name] == s


def test_unknown_test_preset_is_named():
    with pytest.raises(ValueError, match="fog"):
        data_plan.test_plan(("default", "fog"))


def test_training_validation_and_test_seeds_are_disjoint():
    plan = DataPlan()
    train = {s.seed for s in plan.train()}
    val = {s.seed for s in plan.val()}
    test = {s.seed for s in data_plan.test_plan(seqs=10)}
    assert len(train) == len(PRESET_NAMES) * plan.seqs_per_preset
    assert not train & val and not train & test and not val & test


def test_an_added_preset_changes_no_seed_of_the_five():
    five, six = DataPlan(), DataPlan(presets=(*PRESET_NAMES, "yellow"))
    assert six.train()[: len(five.train())] == five.train() and six.val()[:5] == five.val()
    yellow = [s for s in six.train() if s.preset == "yellow"]
    assert [s.seed for s in yellow] == [1500 + k for k in range(8)] and six.val()[5].seed == 1550
    # a subset of the mix keeps each preset's seeds, as the test sets do
    assert DataPlan(presets=("worn",)).train() == [s for s in five.train() if s.preset == "worn"]
    assert data_plan.test_plan(("yellow",), seqs=1)[0].seed == TEST_SEED_BASE + 500
    eight = DataPlan(presets=(*PRESET_NAMES, "yellow", "turns", "yellow_turns"))
    assert eight.train()[: len(six.train())] == six.train()
    assert [s.seed for s in eight.train() if s.preset == "turns"] == [1600 + k for k in range(8)]
    assert [s.seed for s in eight.train() if s.preset == "yellow_turns"] == [1700 + k for k in range(8)]
    ten = DataPlan(presets=(*PRESET_NAMES, "yellow", "turns", "yellow_turns", "end_aisle", "yellow_end_aisle"))
    assert ten.train()[: len(eight.train())] == eight.train()
    assert [s.seed for s in ten.train() if s.preset == "end_aisle"] == [1800 + k for k in range(8)]
    assert [s.seed for s in ten.train() if s.preset == "yellow_end_aisle"] == [1900 + k for k in range(8)]


def test_unknown_training_preset_is_named():
    with pytest.raises(ValueError, match="DataPlan: unknown preset.*fog"):
        DataPlan(presets=("default", "fog"))
    with pytest.raises(ValueError, match="distinct"):
        DataPlan(presets=("default", "worn", "default"))   # its sequences would be trained on twice
    with pytest.raises(ValueError, match="at least one"):
        DataPlan(presets=())


def test_each_render_size_has_its_own_root():
    assert data_plan.sized_root("runs/test", data_plan.RENDER_SIZE) == data_plan.Path("runs/test")
    assert str(data_plan.sized_root("runs/test", (1280, 960))) == "runs/test-1280x960"
    assert data_plan.sized_root("runs/calib", (1280, 960)) != data_plan.sized_root("runs/calib", (960, 640))
