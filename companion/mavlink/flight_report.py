"""What a flight leaves behind: ``history.csv``, ``metrics.json`` and the figures in the log directory.

The metrics are ``companion.metrics.compute_metrics`` of the flown part (the keys of
``slungload sim``) plus exit code, control-loop jitter, link and command statistics and
the errors survived by kind (``errors_*``, ``link_errors_*``).
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from companion.params import VehicleParams

_CONTROLLER_LABELS = ("A", "B", "C", "D", "E")


def flight_metrics(result, vehicle: VehicleParams, *, scenario: str = "flight",
                   maneuver_end_s: float | None = None, duration_s: float | None = None) -> dict[str, Any]:
    """Metrics of ``result`` (a ``companion.mavlink.flight.FlightResult``)."""
    from companion.metrics import compute_metrics
    hist = result.history
    controller = str(result.counters.get("controller", ""))
    m: dict[str, Any] = {}
    if hist and len(hist.get("t_s", ())) > 1:
        m.update(compute_metrics(hist, controller=controller, scenario=scenario,
                                 maneuver_end_s=maneuver_end_s or 0.0, duration_s=duration_s,
                                 wall_time_s=result.wall_time_s))
        m["max_swing_est_deg"] = float(np.nanmax(hist["swing_angle_est_deg"]))
        m["camera_fallback_fraction"] = float(1.0 - np.mean(hist["camera_ok"]))
    else:   # nothing flown (e.g. the link was lost first): every key of `slungload sim`, undefined
        empty = {k: np.zeros(0) for k in ("t_s", "swing_angle_deg", "quad_x_m", "quad_y_m")}
        m.update(compute_metrics(empty, controller=controller, scenario=scenario, wall_time_s=result.wall_time_s))
    # honest outcome (companion/exitcodes.py): a flight flown to its end that is not stable is not 0
    from companion.exitcodes import ExitCode, with_stability
    m["completed"] = int(result.exit_code) == ExitCode.OK          # flown to its end
    if int(result.exit_code) == ExitCode.INTERRUPTED:
        m["stable"] = None      # an interrupted run is not judged (it is not a control failure)
    code = with_stability(result.exit_code, bool(m.get("stable")))
    if code != result.exit_code:
        result.exit_code = code
        result.reason = (f"flown to the end, but the run is not stable (companion.metrics): max swing "
                         f"{_num(m.get('max_swing_deg'))} deg, residual {_num(m.get('residual_swing_deg'))} deg, "
                         f"max XY error {_num(m.get('max_xy_error_m'))} m")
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


def _num(v) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float)) else "--"


def write_flight_logs(result, log_dir: str | Path, *, vehicle: VehicleParams, plots: bool = True,
                      extra_metrics: dict | None = None, scenario: str = "flight",
                      maneuver_end_s: float | None = None, duration_s: float | None = None) -> dict[str, Path]:
    """history.csv, metrics.json and (``plots``) the figures of ``companion.plots.plot_flight`` in ``log_dir``."""
    from companion.flightlog import write_history_csv, write_json
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    hist = result.history
    if hist:
        paths["history"] = write_history_csv(log_dir / "history.csv", hist)
    metrics = flight_metrics(result, vehicle, scenario=scenario, maneuver_end_s=maneuver_end_s,
                             duration_s=duration_s)
    if extra_metrics:
        metrics.update(extra_metrics)
    if plots and hist:
        from companion.plots import plot_flight
        label = str(result.counters.get("controller", "C"))
        try:
            paths.update(plot_flight(hist, log_dir, label=label if label in _CONTROLLER_LABELS else "PX4",
                                     title=scenario))
        except Exception as exc:  # plotting must never lose a flight's log: reported and counted
            print(f"plots skipped: {exc}", file=sys.stderr)
            metrics["errors_plots_" + type(exc).__name__] = metrics.get("errors_plots_" + type(exc).__name__, 0) + 1
    paths["metrics"] = write_json(log_dir / "metrics.json", metrics)
    result.metrics = metrics
    return paths
