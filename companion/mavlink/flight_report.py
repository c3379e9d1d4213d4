"""What a flight leaves behind: ``history.csv``, ``metrics.json`` and the figures in the log directory.

The metrics are ``companion.metrics.compute_metrics`` of the flown part (the keys of
``slungload sim``) plus exit code, control-loop jitter, link and command statistics and
the errors survived by kind (``errors_*``, ``link_errors_*``).

During a flight whose history is streamed (``FlightConfig.history_path``),
:func:`report_progress` flushes the history and replaces metrics.json (atomically)
every ``period_s`` with the metrics so far (``in_progress: true``: rows, time, maximum
swing and XY error, RMS XY error, jitter, link and command statistics), so a killed
process leaves a readable history up to the last second and a metrics.json. At the
end :func:`write_flight_logs` computes the metrics from the file (the columns they
need, one pass) and draws the figures from it decimated; nothing is held in memory.
"""
from __future__ import annotations

import asyncio
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.exitcodes import ExitCode, with_stability
from companion.params import VehicleParams

_CONTROLLER_LABELS = ("A", "B", "C", "D", "E")

#: the history columns the metrics read (``compute_metrics`` and the flight's own keys)
METRIC_COLUMNS = ("t_s", "swing_angle_deg", "quad_x_m", "quad_y_m", "ref_x_m", "ref_y_m", "xy_error_m",
                  "f_oscil_0_N", "f_oscil_1_N", "f_oscil_2_N", "saturated", "quad_qw", "quad_qx", "quad_qy",
                  "quad_qz", "swing_angle_est_deg", "camera_ok", "quad_vx_m_s", "quad_vy_m_s", "quad_vz_m_s")
#: rows a figure is drawn from at most (a longer history is decimated)
PLOT_MAX_ROWS = 20000


def flight_metrics(result, vehicle: VehicleParams, *, scenario: str = "flight",
                   maneuver_end_s: float | None = None, duration_s: float | None = None,
                   window_end_s: float | None = None) -> dict[str, Any]:
    """Metrics of ``result`` (a ``companion.mavlink.flight.FlightResult``).

    ``window_end_s``: the end of a thesis scenario's window (``hitl SCENARIO``: its ``duration_s``). The
    keys of ``slungload sim`` (swing, damping, tracking, ``sim_time_s``, ...) are computed over the rows up
    to it, as the thesis's runs end there; the rows after it (the shaped stop flown because the vehicle
    was moving, ``companion.mavlink.flight_stop``, and the hold at rest) are reported apart
    (:func:`stop_metrics`), the hand-back state is the last row's, and ``stable`` also judges the end of the
    whole flight (after the stop's rest). A vehicle handed back moving (``companion.metrics.handback_problem``)
    turns an exit 0 into 1 (FAILED: not done; docs/reliability.md).
    """
    from companion.flightlog import HistoryFile
    hist = result.history
    if isinstance(hist, HistoryFile):
        hist.preload = list(METRIC_COLUMNS)     # one pass over the file for every column the metrics use
    controller = str(result.counters.get("controller", ""))
    m = _flown_metrics(result, controller=controller, scenario=scenario, maneuver_end_s=maneuver_end_s,
                       duration_s=duration_s, window_end_s=window_end_s)
    from companion.metrics import camera_verdict     # a camera that delivered nothing usable
    cam_used = "camera_frames" in result.counters or bool((result.link or {}).get("camera_samples"))
    cam_problem = camera_verdict(cam_used, m.get("camera_fallback_fraction"))
    m["camera_usable"] = None if not cam_used else cam_problem is None
    if cam_problem and m.get("stable") is not False:
        m["stable"], m["stable_reason"] = None, cam_problem
    m["in_progress"] = False
    _judge_outcome(result, m)
    m["exit_code"] = result.exit_code
    m["exit_name"] = ExitCode(result.exit_code).name if result.exit_code in set(ExitCode) else None
    m["exit_reason"] = result.reason
    m["final_mode"] = result.final_mode
    m.update(getattr(result, "safety", {}) or {})
    # wall-clock intervals in ms: 0.1 us is below the clock's resolution here (no 24.86257900000055)
    m.update({(k if k.startswith("jitter") else f"loop_{k}"): (round(v, 4) if isinstance(v, float) else v)
              for k, v in result.jitter.items()})
    m.update({f"link_{k}": v for k, v in result.link.items()})
    m.update(result.counters)
    return m


def _flown_metrics(result, *, controller: str, scenario: str, maneuver_end_s: float | None,
                   duration_s: float | None, window_end_s: float | None) -> dict[str, Any]:
    """``compute_metrics`` of the flown rows (a thesis scenario's: of its window, the stop and the hand-back
    apart), or every key of ``slungload sim`` undefined when nothing was flown."""
    from companion.metrics import compute_metrics
    hist = result.history
    m: dict[str, Any] = {}
    if hist and len(hist.get("t_s", ())) > 1:
        window = _window(hist, window_end_s)
        # a flight that flew on past the window did not stop early, even when a burst of vehicle states stepped
        # over the window's last tick (the window's last row is then a tick before duration_s)
        flew_through = duration_s is not None and float(hist["t_s"][-1]) >= float(duration_s) - 1e-6
        m.update(compute_metrics(window, controller=controller, scenario=scenario,
                                 maneuver_end_s=maneuver_end_s or 0.0,
                                 duration_s=None if flew_through else duration_s,
                                 wall_time_s=result.wall_time_s, details=True))
        m["max_swing_est_deg"] = float(np.nanmax(window["swing_angle_est_deg"]))
        m["camera_fallback_fraction"] = float(1.0 - np.mean(window["camera_ok"]))
        m["flight_time_s"] = round(float(hist["t_s"][-1]), 6)
        m.update(stop_metrics(hist, result.counters))
        if window is not hist:
            m["thesis_window_end_s"] = float(window_end_s)
            stop_end = _stop_end_s(result.counters)
            whole = compute_metrics(hist, controller=controller, scenario=scenario,
                                    maneuver_end_s=stop_end if stop_end is not None else float(window_end_s),
                                    details=True)
            m.update({k: v for k, v in whole.items() if k.startswith("handback_")})
            if m.get("stable") is True and whole.get("stable") is not True:
                m["stable"] = whole.get("stable")
                m["stable_reason"] = f"after the thesis window: {whole.get('stable_reason')}"
    else:   # nothing flown (e.g. the link was lost first): every key of `slungload sim`, undefined
        empty = {k: np.zeros(0) for k in ("t_s", "swing_angle_deg", "quad_x_m", "quad_y_m")}
        m.update(compute_metrics(empty, controller=controller, scenario=scenario, wall_time_s=result.wall_time_s))
    return m


def _judge_outcome(result, m: dict[str, Any]) -> None:
    """The honest exit code (companion/exitcodes.py), set on ``result``: a flight flown to its end that is
    not stable is not 0 (7), nor one that handed the vehicle back moving (1; docs/reliability.md)."""
    from companion.metrics import handback_problem
    m["completed"] = int(result.exit_code) == ExitCode.OK          # flown to its end
    if int(result.exit_code) == ExitCode.INTERRUPTED:
        m["stable"] = None      # an interrupted run is not judged (it is not a control failure)
    code = with_stability(result.exit_code, bool(m.get("stable")))
    if code != result.exit_code:
        result.exit_code = code
        result.reason = (f"flown to the end, but the run is not stable (companion.metrics): max swing "
                         f"{_num(m.get('max_swing_deg'))} deg, residual {_num(m.get('residual_swing_deg'))} deg, "
                         f"max XY error {_num(m.get('max_xy_error_m'))} m"
                         + (f"; {m['stable_reason']}" if m.get("stable_reason") else ""))
    # never a moving vehicle handed back as done (docs/reliability.md): a run that would exit 0 did not do what was
    # asked (an unstable run stays 7: its motion at the end is the instability's)
    moving = handback_problem(m.get("handback_speed_m_s"))
    if "handback_speed_m_s" in m:
        m["handback_at_rest"] = moving is None
    if moving and int(result.exit_code) == ExitCode.OK:
        result.exit_code = int(ExitCode.FAILED)
        result.reason = moving + (f"; shaped stop refused: {result.counters['stop_refused']}"
                                  if result.counters.get("stop_refused") else
                                  "; no shaped stop flown" if not result.counters.get("stop_mode") else "")


def _window(hist, end_s: float | None):
    """The rows at or before ``end_s`` (the columns the metrics read), or ``hist`` itself when it ends there."""
    t = np.asarray(hist["t_s"], dtype=float)
    if end_s is None or not len(t) or t[-1] <= float(end_s) + 1e-6:
        return hist
    keep = t <= float(end_s) + 1e-6
    return {k: np.asarray(hist[k])[keep] for k in METRIC_COLUMNS if k in hist}


def _stop_end_s(counters) -> float | None:
    """Flight time [s] at which the shaped stop's reference comes to rest, or None (no stop flown)."""
    t0, dur = counters.get("stop_start_s"), counters.get("stop_duration_s")
    if counters.get("stop_mode") != "shaped" or t0 is None or dur is None:
        return None
    return float(t0) + float(dur)


def stop_metrics(hist, counters) -> dict[str, Any]:
    """What the shaped stop did, measured (the plan's own ``stop_*`` keys are in ``counters``).

    ``stop_distance_m``: horizontal distance from the quadrotor's position at the stop's start row to the
    hand-back (last) row; ``stop_peak_tilt_deg``, ``stop_peak_swing_deg``: largest tilt (eq. (3.2)) and swing
    (eq. (3.49)) from the stop's start to the hand-back; ``stop_residual_swing_deg``: largest swing from the
    stop's rest (``stop_start_s + stop_duration_s``) to the hand-back. Empty without a stop.
    """
    end = _stop_end_s(counters)
    if end is None:
        return {}
    t = np.asarray(hist["t_s"], dtype=float)
    during = t >= float(counters["stop_start_s"]) - 1e-6
    if not during.any():
        return {}
    i0 = int(np.argmax(during))
    qx, qy = np.asarray(hist["quad_x_m"], dtype=float), np.asarray(hist["quad_y_m"], dtype=float)
    swing = np.asarray(hist["swing_angle_deg"], dtype=float)

    def peak(a, mask):
        a = a[mask]
        a = a[np.isfinite(a)]
        return round(float(a.max()), 3) if a.size else None

    out: dict[str, Any] = {"stop_distance_m": round(float(np.hypot(qx[-1] - qx[i0], qy[-1] - qy[i0])), 3),
                           "stop_peak_swing_deg": peak(swing, during),
                           "stop_residual_swing_deg": peak(swing, t >= end - 1e-6)}
    if all(f"quad_q{a}" in hist for a in "xy"):
        qx_, qy_ = np.asarray(hist["quad_qx"], dtype=float), np.asarray(hist["quad_qy"], dtype=float)
        tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (qx_ ** 2 + qy_ ** 2), -1.0, 1.0)))   # eq. (3.2)
        out["stop_peak_tilt_deg"] = peak(tilt, during)
    return out


def _num(v) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float)) else "--"


def write_flight_logs(result, log_dir: str | Path, *, vehicle: VehicleParams, plots: bool = True,
                      extra_metrics: dict | None = None, scenario: str = "flight",
                      maneuver_end_s: float | None = None, duration_s: float | None = None,
                      window_end_s: float | None = None) -> dict[str, Path]:
    """history.csv, metrics.json and (``plots``) the figures of ``companion.plots.plot_flight`` in ``log_dir``."""
    from companion.flightlog import HistoryFile, write_history_csv, write_json
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    hist = result.history
    streamed = isinstance(hist, HistoryFile)
    if streamed and hist.path.resolve() == (log_dir / "history.csv").resolve():
        paths["history"] = hist.path                 # already on disk, row by row
    elif hist:
        paths["history"] = write_history_csv(log_dir / "history.csv", hist)
    metrics = flight_metrics(result, vehicle, scenario=scenario, maneuver_end_s=maneuver_end_s,
                             duration_s=duration_s, window_end_s=window_end_s)
    if extra_metrics:
        metrics.update(extra_metrics)
    if plots and hist:
        from companion.plots import plot_flight
        label = str(result.counters.get("controller", "C"))
        try:
            paths.update(plot_flight(hist.decimated(PLOT_MAX_ROWS) if streamed else hist, log_dir, label=label if label in _CONTROLLER_LABELS else "PX4",
                                     title=scenario))
        except Exception as exc:  # plotting must never lose a flight's log: reported and counted
            print(f"plots skipped: {exc}", file=sys.stderr)
            metrics["errors_plots_" + type(exc).__name__] = metrics.get("errors_plots_" + type(exc).__name__, 0) + 1
    if "history" in paths:
        try:     # flight.ulg beside history.csv (docs/logs.md); like the plots, never at the cost of the log
            paths["ulog"] = write_flight_ulog_of(result, log_dir, paths["history"], vehicle=vehicle, scenario=scenario)
        except (OSError, ValueError, struct.error) as exc:        # reported and counted in metrics.json
            print(f"flight.ulg not written: {exc}", file=sys.stderr)
            key = "errors_ulog_" + type(exc).__name__
            metrics[key] = metrics.get(key, 0) + 1
    paths["metrics"] = write_json(log_dir / "metrics.json", metrics)
    result.metrics = metrics
    return paths


def write_flight_ulog_of(result, log_dir: Path, history_path: Path, *, vehicle: VehicleParams,
                         scenario: str) -> Path:
    """``log_dir/flight.ulg`` of a finished flight (``companion.ulog``): the history's columns as topics, the
    vehicle's parameters, the vehicle's STATUSTEXT (from ``log_dir/flight.tlog``) and the flight's events as
    logged strings, all in the vehicle's clock; ``boot_time_utc_us`` from the tlog when it has state messages."""
    from importlib.metadata import PackageNotFoundError, version
    from companion.analysis.tlog_events import vehicle_messages
    from companion.mavlink.link import COMPANION_SYSTEM_ID
    from companion.ulog import LOG_LEVELS, flat_parameters, write_flight_ulog
    texts, boot_utc_us = vehicle_messages(log_dir / "flight.tlog", COMPANION_SYSTEM_ID)
    messages = [(t, sev, f"[vehicle] {text}") for t, sev, text in texts]
    messages += [(t, LOG_LEVELS["INFO"], f"[slungload] {text}") for t, text in result.events]
    params = flat_parameters(vehicle)
    params["swing_period_s"] = float(vehicle.swing_period_s)
    if isinstance(result.jitter.get("rate_hz"), (int, float)):
        params["rate_hz"] = float(result.jitter["rate_hz"])
    try:
        release = version("slungload")
    except PackageNotFoundError:
        release = "unknown"
    info: dict[str, object] = {"sys_name": "slungload", "ver_sw_release_str": release,
                               "slungload_scenario": scenario,
                               "slungload_output": str(result.counters.get("output", "")),
                               "slungload_controller": str(result.counters.get("controller", "")),
                               "slungload_exit_code": int(result.exit_code)}
    if boot_utc_us is not None:
        info["boot_time_utc_us"] = boot_utc_us
    return write_flight_ulog(log_dir / "flight.ulg", history_path, parameters=params, info=info, messages=messages)


def progress_metrics(flight) -> dict[str, Any]:
    """The metrics of a flight still flying (``in_progress: true``), from the rows so far without
    reading the history back: rows, time, max swing, max and RMS XY error, jitter, link, counters."""
    summ = flight.history_log.summary()
    m: dict[str, Any] = {"in_progress": True, "exit_code": None, "phase": flight.phase,
                         "history_rows": summ["rows"], "sim_time_s": summ["t_s"],
                         "max_swing_deg": summ.get("max_swing_angle_deg"),
                         "max_xy_error_m": summ.get("max_xy_error_m"), "rms_xy_error_m": summ.get("rms_xy_error_m")}
    m.update({(k if k.startswith("jitter") else f"loop_{k}"): v for k, v in flight.loop.jitter().items()})
    m.update({f"link_{k}": v for k, v in flight.link_summary().items()})
    m.update(flight.counters())
    return m


async def report_progress(flight, log_dir: str | Path, period_s: float = 1.0, extra_metrics: dict | None = None,
                          errors=None) -> None:
    """Until cancelled: every ``period_s`` (wall) flush the flight's streamed history and replace
    ``log_dir/metrics.json`` with :func:`progress_metrics` (atomic). A failed write is counted in
    ``errors`` (an ``ErrorCounts``; default the flight's) and retried next period."""
    from companion.flightlog import write_json
    path = Path(log_dir) / "metrics.json"
    errors = errors if errors is not None else flight.errors
    t0 = time.monotonic()
    while True:
        await asyncio.sleep(period_s)
        try:
            flight.history_log.flush()
            m = progress_metrics(flight)
            m["wall_time_s"] = time.monotonic() - t0
            if extra_metrics:
                m.update(extra_metrics)
            write_json(path, m)
        except (OSError, ValueError, TypeError) as exc:     # the flight goes on; counted, reported at the end
            errors.record("progress", exc)
