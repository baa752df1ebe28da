"""StageTimer and the run statistics."""

from __future__ import annotations

import pytest

from linemark.profile.measure import STAGES, StageStats, StageTimer, measure_run, peak_rss_mb, summarize


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_stage_timer_with_fake_clock():
    clk = FakeClock()
    timer = StageTimer(clock=clk)
    with timer.stage("stitch"):
        clk.t += 0.003
    with timer.stage("inference"):
        clk.t += 0.010
    with timer.stage("stitch"):  # re-entering adds up
        clk.t += 0.001
    timer.add("publish", 0.5)
    ms = timer.end_frame()
    assert ms == pytest.approx({"stitch": 4.0, "inference": 10.0, "publish": 0.5})
    assert timer.current == {} and len(timer.frames) == 1


def test_stage_time_recorded_even_on_exception():
    clk = FakeClock()
    timer = StageTimer(clock=clk)
    with pytest.raises(RuntimeError), timer.stage("fitting"):
        clk.t += 0.002
        raise RuntimeError("boom")
    assert timer.current["fitting"] == pytest.approx(2.0)


def test_stats_by_hand():
    s = StageStats.from_samples(range(1, 101))  # 1..100
    assert s.median_ms == 50.5 and s.max_ms == 100 and s.p95_ms == pytest.approx(95.05) and s.n == 100


def test_summarize_orders_stages_and_totals():
    frames = [{"inference": 2.0, "decode": 1.0}, {"inference": 4.0, "decode": 1.0, "custom": 1.0}]
    out = summarize(frames)
    assert list(out) == ["decode", "inference", "custom", "total"]
    assert out["total"].median_ms == pytest.approx(4.5)
    assert out["custom"].max_ms == 1.0 and out["custom"].median_ms == 0.5  # missing -> 0 in frame 1
    assert STAGES[0] == "decode" and STAGES[-1] == "publish"


def test_measure_run_skips_warmup():
    class R:
        def __init__(self, i):
            self.stage_ms = {"inference": 100.0 if i == 0 else float(i)}

    mp = measure_run(R, range(5), warmup=1, progress=False, model="m")
    assert mp.frames == 4 and mp.stages["inference"].max_ms == 4.0
    assert mp.median_ms("inference") == 2.5 and mp.median_ms("nope") is None
    assert mp.peak_rss_mb == pytest.approx(peak_rss_mb(), rel=0.5) and mp.peak_rss_mb > 10
    assert 0 <= mp.main_thread_cpu_share <= 1


def test_cpu_share_sees_sleeping():
    import time

    class R:
        stage_ms = {"x": 1.0}

    def sleepy(_):
        time.sleep(0.02)  # wall time without CPU time: like waiting for a busy core
        return R()

    mp = measure_run(sleepy, range(4), warmup=1, progress=False)
    assert mp.main_thread_cpu_share < 0.5


def test_measured_table_warns_under_load():
    from linemark.profile.measure import MeasuredProfile
    from linemark.profile.report import measured_table

    st = summarize([{"fitting": 1.0}])
    busy = MeasuredProfile(st, 1, 1, 100.0, 1.0, "m", host={"cpu": "x", "cores": 2, "loadavg_1m": 9.5})
    quiet = MeasuredProfile(st, 1, 1, 100.0, 1.0, "m", host={"cpu": "x", "cores": 2, "loadavg_1m": 0.5})
    assert "warning: load average 9.5 on 2 cores" in measured_table(busy)
    assert "warning" not in measured_table(quiet) and "fitting" in measured_table(quiet)


def test_peak_rss_reset():
    import mmap

    from linemark.profile.measure import current_rss_mb, reset_peak_rss

    # 100 MiB of anonymous memory mapped and touched page by page, then unmapped: RSS rises and falls for
    # sure (a numpy array may come from, and go back to, an allocator arena the process keeps)
    size = 100 * 2**20
    big = mmap.mmap(-1, size)
    for i in range(0, size, mmap.PAGESIZE):
        big[i] = 1
    rss_with = current_rss_mb()
    assert peak_rss_mb() >= rss_with - 1
    big.close()
    rss_without = current_rss_mb()
    assert rss_without < rss_with - 50
    if not reset_peak_rss():
        pytest.skip("peak RSS cannot be reset on this OS")
    # the high-water mark restarts at the current RSS, below the 100 MiB peak just left behind (the
    # process may hold more from earlier tests, so compare with its own RSS, not an absolute figure)
    after = peak_rss_mb()
    assert after <= rss_without + 10
    assert after < rss_with - 50
