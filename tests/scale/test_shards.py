from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from linemark.errors import ConfigError
from linemark.scale.shards import (
    FrameRange,
    check_coverage,
    group_by_sequence,
    plan_frame_shards,
    split_frames,
)


class TestSplitFrames:
    def test_hand_computed(self):
        assert split_frames(1200, 500, 50) == [(0, 0, 500), (450, 500, 1200)]
        assert split_frames(1300, 500, 50) == [(0, 0, 500), (450, 500, 1000), (950, 1000, 1300)]
        assert split_frames(10, 500, 50) == [(0, 0, 10)]
        assert split_frames(0, 500, 50) == []

    def test_warmup_clipped_at_sequence_start(self):
        assert split_frames(30, 10, 25) == [(0, 0, 10), (0, 10, 20), (0, 20, 30)]

    @given(n=st.integers(0, 3000), size=st.integers(1, 700), warm=st.integers(0, 100))
    def test_covers_every_frame_once(self, n, size, warm):
        parts = split_frames(n, size, warm)
        covered = [i for _, a, b in parts for i in range(a, b)]
        assert covered == list(range(n))
        for w, a, b in parts:
            assert w == max(0, a - warm)
            assert b - a >= min(n, (size + 1) // 2)  # no tiny tail shard
            assert b - a < 2 * size or len(parts) == 1 and b - a == n

    @pytest.mark.parametrize("args", [(10, 0, 5), (10, 5, -1), (-1, 5, 0)])
    def test_bad_arguments(self, args):
        with pytest.raises(ConfigError):
            split_frames(*args)


class TestPlan:
    def test_names_and_groups(self):
        shards = plan_frame_shards([("/data/lot_a", 12), ("/data/lot_b", 5)], shard_frames=5, warmup_frames=3)
        assert [s.name for s in shards] == ["lot_a[0:5]", "lot_a[5:12]", "lot_b[0:5]"]
        assert shards[1].processed == range(2, 12) and shards[1].warmup_frames == 3
        assert shards[1].is_output(5) and not shards[1].is_output(4)
        groups = group_by_sequence(reversed(shards))
        assert list(groups) == ["/data/lot_b", "/data/lot_a"]
        assert [s.start for s in groups["/data/lot_a"]] == [0, 5]
        check_coverage(groups["/data/lot_a"], 12)

    def test_coverage_detects_gap(self):
        with pytest.raises(ConfigError, match="gap"):
            check_coverage([FrameRange("s", 0, 5, 0), FrameRange("s", 6, 9, 3)], 9)
        with pytest.raises(ConfigError, match="end at frame"):
            check_coverage([FrameRange("s", 0, 5, 0)], 9)

    def test_bad_range(self):
        with pytest.raises(ConfigError, match="warmup_start"):
            FrameRange("s", 5, 5, 0)
