"""``slungload soak``: N vehicle-hours of lockstep ``slungload hitl``, with memory and latency curves.

Flies thesis Simulation 1 (hold the position against a swing disturbance, Controller C,
payload from the camera over MAVLink) for ``--vehicle-hours`` of simulated time in lockstep
(``hitl --speed max``) as a subprocess, and samples it every ``--sample-s`` wall seconds:

* ``rss_mb``: the hitl process's resident memory (``/proc/PID/status`` VmRSS; companion and
  vehicle are both in it);
* ``vehicle_s``: the flight time of the last history row (the history is streamed, so the
  file says how far the flight has got);
* ``tick_wall_ms``: the wall time per 10 ms control tick over the sample window (the
  lockstep round trip: vehicle step, telemetry, companion tick, command).

Writes ``OUT/soak.csv`` (those columns plus ``wall_s``), ``OUT/soak.png`` (memory and
latency against vehicle time), ``OUT/soak.json`` (the summary: RSS after warm-up, at the
end, its growth per vehicle-second, latency p50/p99) and the flight's own logs in
``OUT/hitl``. Exit code: the flight's (0 when it flew the whole duration). Measured,
never asserted (the test suite runs a short soak with a memory bound).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

HELP = "soak test: N vehicle-hours of lockstep hitl, resident memory and latency curves (CSV + PNG)"
DESCRIPTION = __doc__

#: vehicle time before the reference RSS sample [s] (imports, first allocations, caches warm)
WARMUP_S = 10.0
#: the columns of soak.csv
SAMPLE_COLUMNS = ("wall_s", "vehicle_s", "rss_mb", "tick_wall_ms")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle-hours", type=float, default=1.0, help="simulated flight time [h] (default: 1)")
    p.add_argument("--out", metavar="DIR", default="runs/soak", help="output directory (default: %(default)s)")
    p.add_argument("--controller", choices=("A", "B", "C", "D", "E"), default="C")
    p.add_argument("--sample-s", type=float, default=1.0, help="wall seconds between samples (default: 1)")
    p.add_argument("--no-plot", action="store_true", help="skip soak.png")


def scenario_toml(duration_s: float) -> str:
    """The built-in sim1 scenario with ``duration_s``."""
    import sim_bridge
    text = (Path(sim_bridge.__file__).parent / "scenarios" / "sim1.toml").read_text()
    lines = [f"duration_s = {float(duration_s)!r}" if ln.startswith("duration_s") else ln for ln in text.splitlines()]
    lines = ['name = "soak"' if ln.startswith("name =") else ln for ln in lines]
    return "\n".join(lines) + "\n"


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid`` [MB] (Linux /proc); NaN once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def last_time_s(history: Path) -> float:
    """``t_s`` of the last whole row of a streamed history (NaN before the first)."""
    try:
        with open(history, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 65536))
            tail = fh.read()
    except OSError:
        return math.nan
    lines = tail.split(b"\n")
    for ln in reversed(lines[:-1]):          # the part after the last newline may be unwritten
        try:
            return float(ln.split(b",", 1)[0])
        except ValueError:
            return math.nan
    return math.nan


def soak(vehicle_hours: float, out: str | Path, controller: str = "C", sample_s: float = 1.0,
         plot: bool = True, stream=sys.stderr) -> tuple[int, dict]:
    """Run the soak; returns (the flight's exit code, the summary of ``soak.json``)."""
    if not (vehicle_hours > 0 and math.isfinite(vehicle_hours)):
        raise ValueError(f"--vehicle-hours must be a positive number, got {vehicle_hours!r}")
    if not (sample_s > 0 and math.isfinite(sample_s)):
        raise ValueError(f"--sample-s must be a positive number, got {sample_s!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    duration = vehicle_hours * 3600.0
    scen = out / "soak_scenario.toml"
    scen.write_text(scenario_toml(duration))
    log = out / "hitl"
    cmd = [sys.executable, "-m", "companion.cli", "hitl", str(scen), "--controller", controller,
           "--out", str(log), "--no-compare", "--no-plots", "--quiet"]
    from companion.flightlog import RowLog
    samples: list[tuple[float, float, float, float]] = []      # wall_s, vehicle_s, rss_mb, tick_wall_ms
    csv_log = RowLog(SAMPLE_COLUMNS, out / "soak.csv", flush_interval_s=0.0)   # streamed: a killed soak keeps it
    wall0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    last_report = wall0
    try:
        prev = None
        while proc.poll() is None:
            time.sleep(sample_s)
            wall = time.monotonic() - wall0
            veh = last_time_s(log / "history.csv")
            rss = rss_mb(proc.pid)
            tick_ms = math.nan
            if prev is not None and math.isfinite(veh) and math.isfinite(prev[1]) and veh > prev[1]:
                tick_ms = (wall - prev[0]) / (veh - prev[1]) * 10.0        # wall ms per 10 ms of vehicle time
            samples.append((wall, veh, rss, tick_ms))
            csv_log.append(samples[-1])
            prev = (wall, veh)
            if stream is not None and time.monotonic() - last_report >= 30.0:
                last_report = time.monotonic()
                print(f"soak: vehicle {veh:8.1f} s of {duration:g} s, RSS {rss:7.1f} MB, "
                      f"{tick_ms:5.2f} ms per tick", file=stream, flush=True)
        _, err = proc.communicate()
    finally:
        csv_log.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    code = proc.returncode
    summary = summarize(samples, duration)
    summary.update(exit_code=code, controller=controller, vehicle_hours=vehicle_hours,
                   wall_time_s=time.monotonic() - wall0)
    write_outputs(out, samples, summary, plot)
    if code != 0 and stream is not None:
        print(f"soak: hitl exited {code}: {(err or '').strip().splitlines()[-1:]}", file=stream)
    return code, summary


def summarize(samples, duration_s: float) -> dict:
    import numpy as np
    if not samples:
        return {"samples": 0}
    a = np.array(samples, dtype=float)
    veh, rss, tick = a[:, 1], a[:, 2], a[:, 3]
    ok = np.isfinite(veh) & np.isfinite(rss)
    warm = ok & (veh >= min(WARMUP_S, 0.2 * duration_s))
    out: dict = {"samples": len(a), "rss_max_mb": float(np.nanmax(rss)) if np.isfinite(rss).any() else None}
    if warm.sum() >= 2:
        i0, i1 = np.nonzero(warm)[0][[0, -1]]
        growth = rss[i1] - rss[i0]
        span = veh[i1] - veh[i0]
        out.update(rss_warm_mb=float(rss[i0]), rss_warm_vehicle_s=float(veh[i0]), rss_end_mb=float(rss[i1]),
                   rss_end_vehicle_s=float(veh[i1]), rss_growth_mb=float(growth),
                   rss_growth_mb_per_vehicle_s=float(growth / span) if span > 0 else None,
                   rss_max_after_warmup_mb=float(rss[warm].max()))
    t = tick[np.isfinite(tick)]
    if t.size:
        out.update(tick_wall_ms_p50=float(np.percentile(t, 50)), tick_wall_ms_p99=float(np.percentile(t, 99)))
    return out


def write_outputs(out: Path, samples, summary: dict, plot: bool) -> None:
    """soak.json and soak.png (soak.csv is streamed during the run)."""
    from companion.flightlog import write_json
    import numpy as np
    a = np.array(samples, dtype=float).reshape(-1, 4)
    write_json(out / "soak.json", summary)
    if plot and len(a):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.0, 5.5), sharex=True, dpi=110)
        ax1.plot(a[:, 1] / 60.0, a[:, 2])
        ax1.set_ylabel("resident memory (MB)")
        ax1.grid(True, alpha=0.3)
        ax1.set_title("lockstep hitl soak (sim1, Controller C)")
        ax2.plot(a[:, 1] / 60.0, a[:, 3], lw=0.8)
        ax2.set_ylabel("wall ms per 10 ms tick")
        ax2.set_xlabel("vehicle time (min)")
        ax2.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "soak.png")
        plt.close(fig)


def run(args: argparse.Namespace) -> int:
    try:
        code, s = soak(args.vehicle_hours, args.out, controller=args.controller, sample_s=args.sample_s,
                       plot=not args.no_plot)
    except ValueError as exc:
        print(f"slungload soak: {exc}", file=sys.stderr)
        return 2
    print(f"soak {args.vehicle_hours:g} vehicle-h: RSS {s.get('rss_warm_mb', math.nan):.1f} MB after warm-up -> "
          f"{s.get('rss_end_mb', math.nan):.1f} MB at the end (max {s.get('rss_max_mb') or math.nan:.1f} MB), "
          f"{s.get('rss_growth_mb_per_vehicle_s') or math.nan:.4f} MB per vehicle-second; "
          f"tick p50 {s.get('tick_wall_ms_p50', math.nan):.2f} ms, p99 {s.get('tick_wall_ms_p99', math.nan):.2f} ms; "
          f"exit {code} -> {args.out}")
    return code


if __name__ == "__main__":  # pragma: no cover
    ap = argparse.ArgumentParser(description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    sys.exit(run(ap.parse_args()))
