"""``slungload analyze LOG.ulg [--companion DIR]``: a PX4 flight log beside the companion's, on PX4's clock.

Reads PX4's ULog (SITL or a real flight: PX4 writes one per flight, in SITL under its working
directory's ``log/DATE/TIME.ulg``) and, with ``--companion DIR``, the companion's log of the same
flight (``DIR/flight.ulg``, else ``DIR/history.csv``: the log directory of ``fly`` or ``hitl``).
Both are stamped in PX4's boot time (the companion's rows carry the time stamp of the telemetry
they used), so nothing is fitted; the check that they line up (the companion's quadrotor position
against PX4's vehicle_local_position) is in metrics.json (``aligned_position_rms_m``,
``clock_offset_s``).

Writes, in --out (default runs/analyze-LOG):
  metrics.json   residual swing per maneuver (``maneuvers``) and after the last (``residual_swing_deg``,
                 the companion's definition; ``residual_swing_est_deg`` from the camera estimate), the swing
                 frequency identified offline (the in-flight estimator run over the log), tracking errors,
                 PX4's motor outputs and thrust margin (1 - the most loaded motor's command)
  tracking.png   north/east: PX4's estimate and setpoint, the companion's reference
  swing.png      swing angle from the camera estimate, maneuvers shaded, residuals marked
  actuators.png  PX4's motor commands, thrust margin, hover-thrust estimate
Definitions: docs/logs.md.

exit codes: 0 written; 2 bad input (a missing or unreadable ULog or companion log, logs of
different flights), naming the file; nothing is written then.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "analyse a PX4 ULog with the companion's log of the same flight: swing, tracking, thrust margin"
DESCRIPTION = __doc__ + """
examples:
  slungload analyze px4w/log/2026-12-24/14_02_37.ulg --companion runs/fly-short-setpoint
  slungload analyze flight.ulg --out /tmp/an --no-plots
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("ulog", metavar="LOG.ulg", help="PX4's ULog of the flight")
    p.add_argument("--companion", metavar="DIR",
                   help="the companion's log directory of the same flight (flight.ulg or history.csv; fly/hitl --log)")
    p.add_argument("--out", metavar="DIR", help="where metrics.json and the figures go (default: runs/analyze-LOG)")
    p.add_argument("--vehicle", metavar="FILE",
                   help="vehicle TOML for the cable mount and the swing-period prior (default: the flight.ulg's "
                        "parameters, else the shipped Pelican)")
    p.add_argument("--no-plots", action="store_true", help="metrics.json only")


def run(args) -> int:
    from companion.analysis.logs import LogError
    from companion.analysis.report import analyze
    from companion.run_dir import run_dir
    vehicle = None
    try:
        if args.vehicle:
            from companion.params import VehicleParams
            vehicle = VehicleParams.from_toml(args.vehicle)
        out = run_dir(args.out, "analyze", Path(args.ulog).stem)
        m = analyze(args.ulog, args.companion, out, vehicle=vehicle, plots=not args.no_plots)
    except (LogError, ValueError, OSError) as exc:
        print(f"slungload analyze: {exc}", file=sys.stderr)
        return 2
    print(f"slungload analyze: {args.ulog}" + (f" with {m['companion_log']}" if "companion_log" in m else "")
          + f" -> {out}", file=sys.stderr)
    for j in m.get("maneuvers", []):
        r = j.get("residual_swing_deg")
        print(f"  maneuver {j['index']}: {j['start_s']:.2f}-{j['end_s']:.2f} s, residual swing "
              + (f"{r:.2f} deg" if r is not None else "-- (next maneuver follows at once)"), file=sys.stderr)
    if "aligned_position_rms_m" in m:
        print(f"  clocks: companion vs PX4 position {m['aligned_position_rms_m']:.4f} m RMS at offset 0 "
              f"(best offset {m['clock_offset_s']:+.3f} s)", file=sys.stderr)
    if m.get("clock_check_ok") is False:
        print(f"slungload analyze: warning: {m['companion_log']} and {args.ulog} do not line up on PX4's clock "
              f"({m['aligned_position_rms_m']:.3f} m RMS at offset 0, best offset {m['clock_offset_s']:+.3f} s): "
              "not the same flight, or a log not stamped in the vehicle's clock", file=sys.stderr)
    if m.get("swing_frequency_hz") is not None:
        print(f"  swing frequency {m['swing_frequency_hz']:.4f} Hz (period {m['swing_period_s']:.3f} s, "
              f"{'confident' if m.get('swing_frequency_confident') else 'not confident'})", file=sys.stderr)
    if m.get("min_thrust_margin") is not None:
        print(f"  thrust margin min {m['min_thrust_margin']:.3f} (max motor command {m['max_motor_output']:.3f})",
              file=sys.stderr)
    return 0
