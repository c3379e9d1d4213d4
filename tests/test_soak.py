"""Issue 14 item 8: a small, bounded soak (45 vehicle-seconds of lockstep hitl): the flight completes
and resident memory grows by no more than a bound per vehicle-second after warm-up (the unbounded
growth measured before issue 14 was about 0.73 MB per vehicle-second). A memory bound, no timing."""
import json

from companion.flightlog import read_history_csv
from tools.soak import soak

#: RSS growth allowed after warm-up [MB per vehicle-second] (a fifth of the growth measured before)
BOUND_MB_PER_S = 0.15


def test_short_soak_keeps_memory_bounded(tmp_path):
    code, s = soak(45.0 / 3600.0, tmp_path, sample_s=0.5, plot=True, stream=None)
    assert code == 0
    assert s["rss_end_vehicle_s"] - s["rss_warm_vehicle_s"] >= 20.0     # a real window, not two samples
    assert s["rss_growth_mb_per_vehicle_s"] <= BOUND_MB_PER_S, s
    c = read_history_csv(tmp_path / "soak.csv")
    assert set(c) == {"wall_s", "vehicle_s", "rss_mb", "tick_wall_ms"} and len(c["rss_mb"]) >= 3
    assert (tmp_path / "soak.png").stat().st_size > 0
    assert json.loads((tmp_path / "soak.json").read_text())["exit_code"] == 0
    h = read_history_csv(tmp_path / "hitl" / "history.csv", ["t_s"])
    assert h["t_s"][-1] >= 45.0 - 1e-6
