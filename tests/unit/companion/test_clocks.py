"""clocks: the wake-up histograms give the percentiles of the samples in constant memory; the
real-time clock's deadline sleep never returns before its deadline (no timing thresholds)."""
import asyncio
import time

import numpy as np

from companion.mavlink.clocks import RateLoop, RealtimeClock, WakeupHistogram, request_realtime_priority


def test_histogram_percentiles_match_numpy_within_a_bin():
    rng = np.random.default_rng(3)
    x = np.abs(rng.normal(0.010, 0.002, 20000))
    h = WakeupHistogram()
    size = h.counts.nbytes
    for v in x:
        h.add(float(v))
    assert h.counts.nbytes == size and h.n == len(x)
    for q in (50, 90, 99):
        assert abs(h.percentile(q) - np.percentile(x, q)) <= h.bin_s
        assert abs(h.deviation_percentile(q, 0.010) - np.percentile(np.abs(x - 0.010), q)) <= h.bin_s
    assert h.percentile(100) == x.max() and h.percentile(0) == x.min()


def test_out_of_range_samples_are_clamped_and_counted():
    h = WakeupHistogram(hi_s=0.1)
    for v in (-5.0, 0.05, 7.0):
        h.add(v)
    assert h.n == 3 and h.counts.sum() == 3 and h.max == 7.0 and h.min == -5.0


def test_deadline_sleep_is_never_early_and_loop_reports_jitter():
    clock = RealtimeClock(spin_s=0.002)
    loop = RateLoop(clock, 200.0)

    async def go():
        late = []
        for _ in range(20):
            t = await loop.tick()
            late.append(clock.now() - t)
        return late

    late = asyncio.run(go())
    assert min(late) >= 0.0
    j = loop.jitter()
    assert j["ticks"] == 20 and "jitter_p99_ms" in j and "lateness_p99_ms" in j


def test_realtime_priority_request_never_raises():
    import os
    msg = request_realtime_priority(1)
    assert isinstance(msg, str)
    if msg.startswith("SCHED_FIFO"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    time.sleep(0)
