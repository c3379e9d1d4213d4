"""A small, bounded soak (45 vehicle-seconds of lockstep hitl): the flight completes
and resident memory grows by no more than a bound per vehicle-second after warm-up (the unbounded
growth measured before the streamed history of docs/companion.md was about 0.73 MB per vehicle-second).
A memory bound, no timing."""
import json

from companion.flightlog import read_history_csv

#: RSS growth allowed after warm-up [MB per vehicle-second] (a fifth of the growth measured before)
BOUND_MB_PER_S = 0.15


def test_short_soak_keeps_memory_bounded(tmp_path):
    """`slungload soak` in its own process: the resident memory measured is the soak's alone (in a pytest
    worker it also held whatever earlier tests of that worker left running: in one full-suite run the
    worker grew 0.68 MB per vehicle-second during the soak, the same soak alone 0.06)."""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "companion.cli", "soak", "--vehicle-hours", str(45.0 / 3600.0),
                        "--out", str(tmp_path), "--sample-s", "0.5"], capture_output=True, text=True, timeout=600)
    code = r.returncode
    assert code == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "soak.json").read_text())
    assert s["rss_end_vehicle_s"] - s["rss_warm_vehicle_s"] >= 20.0     # a real window, not two samples
    assert s["rss_growth_mb_per_vehicle_s"] <= BOUND_MB_PER_S, s
    c = read_history_csv(tmp_path / "soak.csv")
    assert set(c) == {"wall_s", "vehicle_s", "rss_mb", "tick_wall_ms"} and len(c["rss_mb"]) >= 3
    assert (tmp_path / "soak.png").stat().st_size > 0
    assert json.loads((tmp_path / "soak.json").read_text())["exit_code"] == 0
    h = read_history_csv(tmp_path / "hitl" / "history.csv", ["t_s"])
    assert h["t_s"][-1] >= 45.0 - 1e-6
