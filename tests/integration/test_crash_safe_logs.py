"""A flight's history is streamed to disk as it is recorded and metrics.json is
replaced as the flight goes, so `kill -9` of a running `hitl` or `fly` leaves a readable history
(whole rows, the schema's columns) and a metrics.json. Bounded waits, no timing assertions."""
from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from companion import history_schema as hs
from companion.flightlog import read_history_csv

ROWS = 150          # wait for this many rows (1.5 s of flight at 100 Hz) before the kill
BOUND_S = 120.0     # generous bound on the wait (a loaded machine), not a timing assertion


def _rows(path: Path) -> int:
    try:
        with open(path, "rb") as fh:
            return max(0, fh.read().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def _wait_for_logs(log: Path, alive) -> None:
    deadline = time.monotonic() + BOUND_S
    while time.monotonic() < deadline and alive():
        if _rows(log / "history.csv") >= ROWS and (log / "metrics.json").exists():
            return
        time.sleep(0.1)
    raise AssertionError(f"no {ROWS} history rows and metrics.json in {log} within {BOUND_S:g} s")


def _check_left_behind(log: Path) -> None:
    h = read_history_csv(log / "history.csv")
    assert set(h) <= set(hs.FLIGHT_COLUMNS) and "t_s" in h and "swing_angle_deg" in h
    assert len(h["t_s"]) >= ROWS
    assert np.all(np.diff(h["t_s"]) > 0) and np.all(np.isfinite(h["quad_x_m"]))
    # every line is whole: the file ends with a newline and every row has the header's cells
    raw = (log / "history.csv").read_bytes()
    assert raw.endswith(b"\n")
    lines = raw.decode().splitlines()
    assert {len(line.split(",")) for line in lines} == {len(lines[0].split(","))}
    m = json.loads((log / "metrics.json").read_text())
    assert m["in_progress"] is True and m["exit_code"] is None
    assert m["history_rows"] >= 1 and m["max_swing_deg"] is not None


def test_kill_9_of_running_hitl_leaves_history_and_metrics(tmp_path):
    log = tmp_path / "hitl"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "hitl", "sim1", "--out", str(log),
                             "--no-compare", "--no-plots", "--quiet"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_logs(log, lambda: proc.poll() is None)
        assert proc.poll() is None, "hitl ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    _check_left_behind(log)


def test_kill_9_of_running_fly_leaves_history_and_metrics(tmp_path):
    from fly_process import start_fly, start_vehicle

    async def main():
        proc, port, _lines = await start_fly(tmp_path)     # fly binds port 0 itself
        vehicle = await start_vehicle(port)
        log = tmp_path / "log"
        try:
            deadline = time.monotonic() + BOUND_S
            while time.monotonic() < deadline and proc.returncode is None:
                if _rows(log / "history.csv") >= ROWS and (log / "metrics.json").exists():
                    break
                await asyncio.sleep(0.1)
            assert proc.returncode is None, "fly ended before it could be killed"
            proc.send_signal(signal.SIGKILL)
            assert await asyncio.wait_for(proc.wait(), 30) == -signal.SIGKILL
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            await vehicle.stop()
        return log

    _check_left_behind(asyncio.run(main()))


def test_rowlog_streamed_file_equals_memory_and_cut_last_line_is_ignored(tmp_path):
    from companion.flightlog import HistoryFile, RowLog
    rng = np.random.default_rng(7)
    names = ["t_s", "swing_angle_deg", "xy_error_m"]
    rows = np.column_stack([np.arange(500) * 0.01, rng.normal(0, 5, 500), np.abs(rng.normal(0, 1, 500))])
    rows[10, 1] = np.nan
    mem, disk = RowLog(names, track=names[1:]), RowLog(names, tmp_path / "h.csv", track=names[1:])
    for r in rows:
        mem.append(r)
        disk.append(r)
    assert mem.summary() == disk.summary()
    assert disk.summary()["max_swing_angle_deg"] == np.nanmax(rows[:, 1])
    disk.close()
    with open(tmp_path / "h.csv", "a") as fh:
        fh.write("5.0,1.2")                         # a row cut by a kill: no newline
    h, m = HistoryFile(tmp_path / "h.csv"), mem.history()
    for n in names:
        assert np.array_equal(h[n], m[n], equal_nan=True)
    d = h.decimated(max_rows=100, columns=["t_s"])
    assert list(d) == ["t_s"] and len(d["t_s"]) == 100 and d["t_s"][1] == rows[5, 0]
