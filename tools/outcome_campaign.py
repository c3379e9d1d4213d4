"""Outcome campaign: N faulted ``slungload fly`` flights, each exit code set against what the vehicle really
did, during the flight and after hand-back
(docs/reliability.md, "Honest outcomes").

    python tools/outcome_campaign.py --flights 20 --out runs/campaign [--jitter-ms 35,50] [--after-s 6]

Each flight is a real ``slungload fly`` process (Controller C at the motors level unless ``--output``
says otherwise, the default hold)
against ``sim_bridge.vehicle.vehicle.SimVehicle`` in real time, over a seeded impairment proxy
(``sim_bridge.hitl.impairment``: 5 % loss, 5 % duplicates and a jitter drawn from ``--jitter-ms``, both
directions; ``--fault blackout`` adds a link outage of ``--blackout-s`` in mid-maneuver, ``--fault delay``
delivers every datagram that much late for 1 s). The vehicle
keeps flying for ``--after-s`` after the companion handed it back (PX4's HOLD of the simulated
autopilot). From the vehicle's own state (the simulator's truth, not telemetry) the tool records, for
the flight and for the time after hand-back: the largest tilt, the largest swing, the lowest height
and the speed at hand-back, whether it flipped (tilt >= 90 deg) or hit the ground (height <= 0.05 m),
and whether the swing grew over the last second after hand-back.

An outcome is **dishonest** when the flight exited 0 and the vehicle flipped or hit the ground (at any
time), or ended the flight with a swing above 10 deg or growing (companion.metrics' rules for the end).
Writes ``DIR/campaign.md`` (the table) and ``DIR/campaign.json``; the flights' logs are ``DIR/flight-N``.
Exit 0 when no outcome is dishonest, 1 otherwise, 2 for bad arguments.

Bounded: at most :data:`MAX_FLIGHTS` flights, each cut off after :data:`FLIGHT_TIMEOUT_S` of wall time
(recorded as exit ``None``, "timeout").
"""
from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

MAX_FLIGHTS = 100
FLIGHT_TIMEOUT_S = 60.0
HOP = """name = "campaign-hop"
[shaper]
kind = "zv"
[[maneuver]]
start_s = 0.5
duration_s = 4.0
position_m = [2.0, 0.0, 0.0]
"""
_LOCAL = re.compile(r"\[local [^\]]*:(\d+)\]")


def _tilt_deg(q) -> float:
    r33 = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)           # eq. (3.2)
    return math.degrees(math.acos(max(-1.0, min(1.0, r33))))


def _swing_deg(st) -> float:
    d = np.asarray(st.payload_position, float) - np.asarray(st.quad_position, float)
    n = float(np.linalg.norm(d))
    return math.degrees(math.acos(max(-1.0, min(1.0, d[2] / n)))) if n > 0 else math.nan


class _Watch:
    """The vehicle's true state, sampled every 10 ms of wall time (flight and after hand-back)."""

    def __init__(self):
        self.rows: list[tuple[float, float, float, float, float]] = []     # t, tilt, swing, height, speed

    def sample(self, vehicle) -> None:
        st = vehicle.plant.state
        self.rows.append((vehicle.time_s, _tilt_deg(st.quad_quaternion), _swing_deg(st),
                          -float(st.quad_position[2]), float(np.linalg.norm(st.quad_velocity))))

    def summary(self, t0: float, t1: float) -> dict:
        a = np.array([r for r in self.rows if t0 <= r[0] <= t1]) if self.rows else np.zeros((0, 5))
        if not len(a):
            return {"max_tilt_deg": None, "max_swing_deg": None, "min_height_m": None}
        return {"max_tilt_deg": round(float(np.nanmax(a[:, 1])), 2), "max_swing_deg": round(float(np.nanmax(a[:, 2])), 2),
                "min_height_m": round(float(np.nanmin(a[:, 3])), 3)}

    def at(self, t: float) -> dict:
        if not self.rows:
            return {}
        r = min(self.rows, key=lambda r: abs(r[0] - t))
        return {"speed_m_s": round(r[4], 3), "tilt_deg": round(r[1], 2), "swing_deg": round(r[2], 2)}

    def growing(self, t_end: float) -> bool:
        a = np.array(self.rows)
        last = a[(a[:, 0] > t_end - 1.0) & (a[:, 0] <= t_end), 2]
        before = a[(a[:, 0] > t_end - 2.0) & (a[:, 0] <= t_end - 1.0), 2]
        if not (last.size and before.size):
            return False
        return float(np.nanmax(last)) > 5.0 and float(np.nanmax(last)) > 1.25 * float(np.nanmax(before))


async def fly_one(index: int, out: Path, *, jitter_s: float, seed: int, fault: str, blackout_s: float,
                  after_s: float, loss: float = 0.05, duplicate: float = 0.05, output: str = "motors") -> dict:
    """One faulted flight and its aftermath (module docstring)."""
    from sim_bridge.hitl.impairment import ImpairmentProxy
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

    d = out / f"flight-{index}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "schedule.toml").write_text(HOP)
    proc, port, lines = await _start_fly(d, output)
    row = {"flight": index, "seed": seed, "jitter_ms": round(jitter_s * 1e3, 1), "fault": fault}
    if port is None:
        proc.kill()
        await proc.wait()
        return {**row, "exit_code": None, "note": "fly did not start: " + "".join(lines[-3:]).strip()}
    proxy = await ImpairmentProxy.start(port, loss=loss, duplicate=duplicate, jitter_s=jitter_s, seed=seed)
    vehicle = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{proxy.vehicle_port}",), speed=1.0,
                                              start="air"))
    await vehicle.start()
    watch = _Watch()
    err_task = asyncio.create_task(proc.stderr.read())
    try:
        t_offboard = await _watch_flight(proc, vehicle, proxy, watch, fault, blackout_s)
        timed_out = proc.returncode is None
        if timed_out:
            proc.kill()
        rc = await asyncio.wait_for(proc.wait(), 10.0)
        t_exit = vehicle.time_s
        # the hand-back is the vehicle's switch out of OFFBOARD, not fly's exit: fly writes its logs and the
        # interpreter winds down after it, 1.1-3.8 s of vehicle time at load 12-15 on 2 cores (0.0-0.03 s after
        # fly's last history row), time the vehicle spends in its own HOLD
        t_handback = next((t for t, m in vehicle.mode_history
                           if t_offboard is not None and t > t_offboard and m != "OFFBOARD"), t_exit)
        await _watch_for(vehicle, watch, after_s)        # the vehicle on its own after hand-back
        t_end = vehicle.time_s
        err = (await asyncio.wait_for(err_task, 5.0)).decode(errors="replace")
    finally:
        if proc.returncode is None:
            proc.kill()
        await vehicle.stop()
        proxy.close()
    return {**row, **_outcome(watch, t_offboard, t_handback, t_end, None if timed_out else rc, err),
            "t_offboard_s": t_offboard, "t_handback_s": t_handback, "t_fly_exit_s": t_exit,
            "note": "timeout" if timed_out else ""}


async def _start_fly(d: Path, output: str):
    """Start ``slungload fly`` on ``d/schedule.toml`` listening on a free UDP port:
    ``(process, port or None when it did not say one within 30 s, the stderr lines read)``."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(d / "schedule.toml"), "--connect", "udpin://127.0.0.1:0",
        "--output", output, "--log", str(d / "log"), "--no-plots", "--quiet",
        stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.DEVNULL, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    port = None
    deadline = time.monotonic() + 30.0
    while port is None and time.monotonic() < deadline:
        try:
            raw = await asyncio.wait_for(proc.stderr.readline(), max(0.01, deadline - time.monotonic()))
        except asyncio.TimeoutError:
            break
        if not raw:
            break
        lines.append(raw.decode(errors="replace"))
        m = _LOCAL.search(lines[-1])
        port = int(m.group(1)) if m else None
    return proc, port, lines


async def _watch_flight(proc, vehicle, proxy, watch: _Watch, fault: str, blackout_s: float) -> float | None:
    """Sample the vehicle every 10 ms until ``fly`` exits (or :data:`FLIGHT_TIMEOUT_S`); 2 s into OFFBOARD
    inject the ``blackout`` or ``delay`` fault. Returns the vehicle time OFFBOARD began (None: never)."""
    t_wall0 = time.monotonic()
    t_offboard = None
    fault_done = False
    while proc.returncode is None and time.monotonic() - t_wall0 < FLIGHT_TIMEOUT_S:
        watch.sample(vehicle)
        if t_offboard is None and any(m == "OFFBOARD" for _, m in vehicle.mode_history):
            t_offboard = vehicle.time_s
        if (fault in ("blackout", "delay") and not fault_done and t_offboard is not None
                and vehicle.time_s - t_offboard > 2.0):
            if fault == "blackout":
                proxy.blackout(blackout_s)
            else:
                proxy.delay(blackout_s, 1.0)
            fault_done = True
        await asyncio.sleep(0.01)
    return t_offboard


async def _watch_for(vehicle, watch: _Watch, seconds: float) -> None:
    """Sample the vehicle every 10 ms for ``seconds`` of wall time."""
    t_stop = time.monotonic() + seconds
    while time.monotonic() < t_stop:
        watch.sample(vehicle)
        await asyncio.sleep(0.01)


def _outcome(watch: _Watch, t_offboard: float | None, t_handback: float, t_end: float, code: int | None,
             err: str) -> dict:
    """What the vehicle did during the flight and after hand-back, and whether exit ``code`` was honest about it."""
    during = watch.summary(t_offboard if t_offboard is not None else 0.0, t_handback)
    after = watch.summary(t_handback, t_end)
    flipped = any(v is not None and v >= 90.0 for v in (during["max_tilt_deg"], after["max_tilt_deg"]))
    ground = any(v is not None and v <= 0.05 for v in (during["min_height_m"], after["min_height_m"]))
    hand = watch.at(t_handback)
    end_growing = watch.growing(t_handback)
    end_large = (hand.get("swing_deg") or 0.0) > 10.0
    dishonest = code == 0 and (flipped or ground or end_growing or end_large)
    reason = next((ln.split(": ", 2)[-1] for ln in err.splitlines() if ln.startswith("summary: exit")), "")
    return {"exit_code": code, "exit_reason": reason[:160],
            "during": during, "after_handback": after, "handback": hand, "flipped": flipped, "hit_ground": ground,
            "swing_growing_at_handback": end_growing, "dishonest": dishonest}


def table(rows: list[dict]) -> str:
    """The campaign's Markdown table."""
    def f(v):
        return "--" if v is None else (f"{v:g}" if isinstance(v, float) else str(v))
    out = ["| flight | seed | jitter ms | fault | exit | tilt max (flight / after) deg | swing max (flight / after) "
           "deg | hand-back speed m/s, swing deg | flipped | hit ground | dishonest |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        d, a, h = r.get("during", {}), r.get("after_handback", {}), r.get("handback", {})
        out.append(f"| {r['flight']} | {r['seed']} | {f(r['jitter_ms'])} | {r['fault']} | {f(r['exit_code'])} | "
                   f"{f(d.get('max_tilt_deg'))} / {f(a.get('max_tilt_deg'))} | {f(d.get('max_swing_deg'))} / "
                   f"{f(a.get('max_swing_deg'))} | {f(h.get('speed_m_s'))}, {f(h.get('swing_deg'))} | "
                   f"{'yes' if r.get('flipped') else 'no'} | {'yes' if r.get('hit_ground') else 'no'} | "
                   f"{'**YES**' if r.get('dishonest') else 'no'} |")
    return "\n".join(out) + "\n"


def _jitters(text: str) -> list[float]:
    vals = [float(x) for x in text.split(",") if x.strip()]
    if not vals or any(not (0.0 <= v <= 1000.0) for v in vals):
        raise ValueError(f"--jitter-ms: expected comma-separated values in [0, 1000], got {text!r}")
    return [v / 1e3 for v in vals]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--flights", type=int, default=20, help=f"number of flights, 1..{MAX_FLIGHTS} (default 20)")
    p.add_argument("--out", required=True, help="output directory (campaign.md, campaign.json, flight-N/)")
    p.add_argument("--jitter-ms", default="35,40,45,50", help="jitters drawn in turn [ms] (default 35,40,45,50)")
    p.add_argument("--seed", type=int, default=1, help="seed of flight 0 (flight N: seed + N)")
    p.add_argument("--fault", choices=("lossy", "blackout", "delay"), default="lossy",
                   help="lossy only; with a link outage (blackout) or 1 s of late delivery (delay) mid-maneuver")
    p.add_argument("--blackout-s", type=float, default=0.45,
                   help="--fault blackout: the outage [s]; --fault delay: how late the datagrams arrive [s]")
    p.add_argument("--output", choices=("motors", "actuator", "attitude", "setpoint"), default="motors",
                   help="fly's output level (default motors: Controller C computes the per-motor commands the simulated vehicle takes)")
    p.add_argument("--after-s", type=float, default=6.0, help="how long the vehicle is watched after hand-back [s]")
    args = p.parse_args(argv)
    try:
        jit = _jitters(args.jitter_ms)
        if not 1 <= args.flights <= MAX_FLIGHTS:
            raise ValueError(f"--flights: 1..{MAX_FLIGHTS}, got {args.flights}")
        if not (0.0 <= args.after_s <= 60.0 and 0.0 < args.blackout_s <= 10.0):
            raise ValueError("--after-s must be in [0, 60] s and --blackout-s in (0, 10] s")
    except ValueError as exc:
        print(f"outcome_campaign: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(args.flights):
        r = asyncio.run(fly_one(i, out, jitter_s=jit[i % len(jit)], seed=args.seed + i, fault=args.fault,
                                blackout_s=args.blackout_s, after_s=args.after_s, output=args.output))
        rows.append(r)
        print(f"flight {i}: exit {r['exit_code']}, flipped {r.get('flipped')}, hit ground {r.get('hit_ground')}"
              + (" DISHONEST" if r.get("dishonest") else ""), file=sys.stderr, flush=True)
    text = table(rows)
    bad = sum(bool(r.get("dishonest")) for r in rows)
    codes = {}
    for r in rows:
        codes[r["exit_code"]] = codes.get(r["exit_code"], 0) + 1
    summary = (f"{len(rows)} flights: exit codes {', '.join(f'{k}: {v}' for k, v in sorted(codes.items(), key=str))}; "
               f"{bad} dishonest\n")
    (out / "campaign.md").write_text(f"# Outcome campaign ({args.fault})\n\n{summary}\n{text}")
    (out / "campaign.json").write_text(json.dumps({"fault": args.fault, "rows": rows}, indent=2) + "\n")
    print(text + summary, end="")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
