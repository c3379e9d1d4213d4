"""``slungload analyze``'s work: read PX4's ULog and the companion's log, put them on PX4's clock, write
metrics.json and the figures (tracking, swing from the camera estimate, PX4's motor outputs and thrust margin).

The numbers are those of ``companion.analysis.flight_analysis`` (definitions there); the files:

* ``metrics.json``: flat keys plus ``maneuvers`` (one entry per maneuver), documented in docs/logs.md;
* ``tracking.png``: north/east position: PX4's estimate, PX4's setpoint, the companion's reference;
* ``swing.png``: the swing angle from the camera estimate (and the true one when the log has it), maneuvers
  shaded, each maneuver's residual marked;
* ``actuators.png``: PX4's normalised motor commands and the thrust margin, hover-thrust estimate beside it.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from companion.analysis import flight_analysis as fa
from companion.analysis.logs import LogError, has_topic, open_ulog, read_companion_history, topic

#: the PX4 topics read (others are not loaded)
PX4_TOPICS = ("vehicle_local_position", "trajectory_setpoint", "actuator_motors", "hover_thrust_estimate",
              "vehicle_status")
#: the shared-clock check passes below this RMS position difference at offset 0 [m] and best offset [s]
CLOCK_CHECK_RMS_M = 0.25
CLOCK_CHECK_OFFSET_S = 0.05
#: PX4's nav_state of OFFBOARD (vehicle_status.msg NAVIGATION_STATE_OFFBOARD)
NAV_STATE_OFFBOARD = 14


def _px4(path: Path) -> dict[str, Any]:
    ulog = open_ulog(path, PX4_TOPICS)
    if not has_topic(ulog, "vehicle_local_position"):
        raise LogError(f"{path}: no vehicle_local_position in the ULog (not a PX4 flight log?)")
    out: dict[str, Any] = {"ulog": ulog}
    lp = topic(ulog, "vehicle_local_position", path)
    out["t"] = lp["timestamp"] * 1e-6
    out["pos"] = np.column_stack([lp["x"], lp["y"], lp["z"]]).astype(float)
    out["vel"] = np.column_stack([lp["vx"], lp["vy"], lp["vz"]]).astype(float)
    if has_topic(ulog, "trajectory_setpoint"):
        sp = topic(ulog, "trajectory_setpoint", path)
        out["sp_t"] = sp["timestamp"] * 1e-6
        out["sp"] = np.column_stack([sp[f"position[{i}]"] for i in range(3)]).astype(float)
    if has_topic(ulog, "actuator_motors"):
        am = topic(ulog, "actuator_motors", path)
        cols = [k for k in sorted(am, key=lambda k: (len(k), k)) if k.startswith("control[")]
        u = np.column_stack([am[c] for c in cols]).astype(float)
        used = np.any(np.isfinite(u), axis=0)
        out["motor_t"] = am["timestamp"] * 1e-6
        out["motors"] = u[:, used]
    if has_topic(ulog, "hover_thrust_estimate"):
        ht = topic(ulog, "hover_thrust_estimate", path)
        out["hover_t"], out["hover"] = ht["timestamp"] * 1e-6, ht["hover_thrust"].astype(float)
    if has_topic(ulog, "vehicle_status"):
        vs = topic(ulog, "vehicle_status", path)
        out["status_t"], out["nav_state"] = vs["timestamp"] * 1e-6, vs["nav_state"].astype(int)
    return out


def _offboard_s(px4) -> float | None:
    if "nav_state" not in px4:
        return None
    t, ns = px4["status_t"], px4["nav_state"]
    dt = np.diff(np.append(t, px4["t"][-1]))
    return float(np.sum(dt[ns == NAV_STATE_OFFBOARD]))


def _window(t, lo, hi):
    t = np.asarray(t)
    return (t >= lo) & (t <= hi)


def analyze(ulog_path: str | Path, companion_dir: str | Path | None, out_dir: str | Path, *,
            vehicle=None, plots: bool = True) -> dict[str, Any]:
    """Analyse ``ulog_path`` (and the companion's log in ``companion_dir``); write ``out_dir``/metrics.json and
    the figures. Raises :class:`LogError` for an unreadable log (nothing written then)."""
    ulog_path, out_dir = Path(ulog_path), Path(out_dir)
    px4 = _px4(ulog_path)
    ulog = px4["ulog"]
    m: dict[str, Any] = {"px4_log": str(ulog_path), "px4_sys_name": ulog.msg_info_dict.get("sys_name"),
                         "px4_ver_sw": ulog.msg_info_dict.get("ver_sw"),
                         "px4_duration_s": (ulog.last_timestamp - ulog.start_timestamp) * 1e-6,
                         "px4_offboard_s": _offboard_s(px4),
                         # pyulog found a damaged stretch and skipped it (the rest is still analysed)
                         "px4_log_corrupt": bool(ulog.file_corruption)}
    if "motors" in px4:
        margin = fa.thrust_margin(px4["motors"])
        m["max_motor_output"] = fa.finite_max(px4["motors"])
        m["min_thrust_margin"] = fa.finite_min(margin)
    if "hover" in px4:
        m["hover_thrust_estimate"] = fa.finite_last(px4["hover"])
    hist = None
    if companion_dir is not None:
        hist, source = read_companion_history(companion_dir)
        if "vehicle_t_s" not in hist:
            raise LogError(f"{source}: no vehicle_t_s column (a sim history, not a flight against a vehicle)")
        m["companion_log"] = str(source)
        _companion_metrics(m, hist, px4, Path(companion_dir), vehicle)
    out_dir.mkdir(parents=True, exist_ok=True)
    if plots:
        m.update(_plots(px4, hist, m.get("maneuvers", []), out_dir, ulog_path.name))
    from companion.flightlog import write_json
    write_json(out_dir / "metrics.json", m)
    return m


def _companion_metrics(m, hist, px4, folder: Path, vehicle) -> None:
    t = hist["vehicle_t_s"]
    try:
        m.update(fa.clock_check(t, hist["quad_x_m"], hist["quad_y_m"], px4["t"], px4["pos"][:, 0], px4["pos"][:, 1]))
    except ValueError as exc:
        raise LogError(f"{folder}: {exc}") from None
    # one clock: the positions agree at offset 0 (measured: 0.0000 m on PX4 v1.17 SITL); a log of another
    # flight, or one not stamped in the vehicle's clock, does not
    m["clock_check_ok"] = bool(m["aligned_position_rms_m"] <= CLOCK_CHECK_RMS_M
                               and abs(m["clock_offset_s"]) <= CLOCK_CHECK_OFFSET_S)
    m["companion_start_s"], m["companion_end_s"] = float(t[0]), float(t[-1])
    swing = hist.get("swing_angle_deg")
    est = hist.get("swing_angle_est_deg")
    mans = fa.maneuvers(t, hist.get("maneuver_index", np.zeros_like(t)), hist.get("maneuvering", np.zeros_like(t)))
    motors_t = px4.get("motor_t")
    attach, period, g = _vehicle_constants(folder, vehicle)
    half = 0.5 * period
    entries = []
    for j, man in enumerate(mans):
        last = j == len(mans) - 1
        e: dict[str, Any] = {"index": man.index, "start_s": man.start_s, "end_s": man.end_s,
                             "window_end_s": man.window_end_s,
                             "residual_swing_deg": fa.residual_swing_deg(t, swing, man, last, half)
                             if swing is not None else None,
                             "residual_swing_est_deg": fa.residual_swing_deg(t, est, man, last, half)
                             if est is not None else None,
                             "max_swing_est_deg": fa.finite_max(est[_window(t, man.start_s, man.window_end_s)])
                             if est is not None else None}
        if motors_t is not None:
            w = _window(motors_t, man.start_s, man.window_end_s)
            e["min_thrust_margin"] = fa.finite_min(fa.thrust_margin(px4["motors"][w])) if w.any() else None
            e["max_motor_output"] = fa.finite_max(px4["motors"][w]) if w.any() else None
        entries.append(e)
    m["maneuvers"] = entries
    m["n_maneuvers"] = len(entries)
    if entries:
        m["residual_swing_deg"] = entries[-1]["residual_swing_deg"]
        m["residual_swing_est_deg"] = entries[-1]["residual_swing_est_deg"]
        m["maneuver_end_s"] = entries[-1]["end_s"]
    m["max_swing_deg"] = fa.finite_max(swing) if swing is not None else None
    m["max_swing_est_deg"] = fa.finite_max(est) if est is not None else None
    # tracking: PX4's estimate at the companion's rows against the companion's reference
    if "ref_x_m" in hist:
        px = np.interp(t, px4["t"], px4["pos"][:, 0])
        py = np.interp(t, px4["t"], px4["pos"][:, 1])
        err = np.hypot(hist["ref_x_m"] - px, hist["ref_y_m"] - py)
        m["rms_xy_error_m"], m["max_xy_error_m"] = fa.rms(err), fa.finite_max(err)
    if "sp_t" in px4:
        w = _window(px4["t"], t[0], t[-1])
        sx = np.interp(px4["t"][w], px4["sp_t"], px4["sp"][:, 0])
        sy = np.interp(px4["t"][w], px4["sp_t"], px4["sp"][:, 1])
        m["rms_xy_setpoint_error_m"] = fa.rms(np.hypot(sx - px4["pos"][w, 0], sy - px4["pos"][w, 1]))
    if motors_t is not None:
        w = _window(motors_t, t[0], t[-1])
        m["min_thrust_margin_companion"] = fa.finite_min(fa.thrust_margin(px4["motors"][w])) if w.any() else None
    # the swing frequency identified offline: the in-flight estimator over the log
    if all(c in hist for c in ("payload_est_x_m", "camera_ok", "quad_qw")):
        vel = np.column_stack([np.interp(t, px4["t"], px4["vel"][:, i]) for i in range(3)])   # PX4's, aligned
        from companion import history_schema as hs

        def cols(names):
            return np.column_stack([hist[c] for c in names])
        m["swing_period_prior_s"] = period
        m.update(fa.offline_swing_frequency(
            t, cols(hs.position_columns("payload_est")), cols(hs.position_columns("quad")), vel,
            cols(hs.quaternion_columns("quad")), cols(hs.body_rate_columns("quad")), hist["camera_ok"],
            attach, period, g))
    own = folder / "metrics.json"
    if own.is_file():
        try:
            mine = json.loads(own.read_text())
        except ValueError:
            mine = {}
        r = mine.get("residual_swing_deg")
        m["companion_residual_swing_deg"] = r
        if isinstance(r, (int, float)) and isinstance(m.get("residual_swing_deg"), (int, float)):
            m["residual_swing_difference_deg"] = abs(m["residual_swing_deg"] - r)


def _vehicle_constants(folder: Path, vehicle) -> tuple[tuple[float, float, float], float, float]:
    """Cable mount [m], swing-period prior [s], g: from flight.ulg's parameters when there, else ``vehicle``
    (a VehicleParams; default the shipped Pelican)."""
    ulg = folder / "flight.ulg"
    if vehicle is None and ulg.is_file():
        p = open_ulog(ulg, ["slungload_flight"]).initial_parameters
        keys = [f"cables_0_quad_attachment_m_{i}" for i in range(3)]
        if all(k in p for k in keys) and "swing_period_s" in p and "gravity_m_s2" in p:
            return tuple(float(p[k]) for k in keys), float(p["swing_period_s"]), float(p["gravity_m_s2"])
    if vehicle is None:
        from companion.params import VehicleParams
        vehicle = VehicleParams.from_toml()
    return tuple(vehicle.cables[0].quad_attachment_m), float(vehicle.swing_period_s), float(vehicle.gravity_m_s2)


def _plots(px4, hist, mans, out_dir: Path, title: str) -> dict[str, str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths: dict[str, str] = {}
    lo, hi = (hist["vehicle_t_s"][0] - 2.0, hist["vehicle_t_s"][-1] + 2.0) if hist is not None else \
        (px4["t"][0], px4["t"][-1])
    w = _window(px4["t"], lo, hi)
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 6.0), dpi=110, sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("north", "east"))):
        ax.plot(px4["t"][w], px4["pos"][w, i], label="PX4 estimate (vehicle_local_position)")
        if "sp_t" in px4:
            ws = _window(px4["sp_t"], lo, hi)
            ax.plot(px4["sp_t"][ws], px4["sp"][ws, i], "--", label="PX4 setpoint (trajectory_setpoint)")
        if hist is not None and "ref_x_m" in hist:
            ax.plot(hist["vehicle_t_s"], hist[("ref_x_m", "ref_y_m")[i]], ":", label="companion reference")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(f"{title}: tracking")
    axes[1].set_xlabel("PX4 time since boot [s]")
    paths["plot_tracking"] = str(_save(plt, fig, out_dir / "tracking.png"))
    if hist is not None and "swing_angle_est_deg" in hist:
        fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=110)
        t = hist["vehicle_t_s"]
        ax.plot(t, hist["swing_angle_est_deg"], label="camera estimate")
        s = hist.get("swing_angle_deg")
        if s is not None and not np.allclose(s, hist["swing_angle_est_deg"], equal_nan=True):
            ax.plot(t, s, "--", label="true (simulator)")
        for j, man in enumerate(mans):
            ax.axvspan(man["start_s"], man["end_s"], color="0.85", label="maneuver" if j == 0 else None)
            r = man.get("residual_swing_est_deg")
            if r is not None:
                ax.hlines(r, man["end_s"], man["window_end_s"], colors="tab:red",
                          label="residual" if j == len(mans) - 1 else None)
        ax.set_xlabel("PX4 time since boot [s]")
        ax.set_ylabel("swing angle [deg]")
        ax.set_title(f"{title}: swing angle from the camera")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        paths["plot_swing"] = str(_save(plt, fig, out_dir / "swing.png"))
    if "motors" in px4:
        fig, axes = plt.subplots(2, 1, figsize=(7.0, 6.0), dpi=110, sharex=True)
        wm = _window(px4["motor_t"], lo, hi)
        for i in range(px4["motors"].shape[1]):
            axes[0].plot(px4["motor_t"][wm], px4["motors"][wm, i], lw=0.8, label=f"motor {i + 1}")
        axes[0].set_ylabel("motor command [0-1]")
        axes[0].set_title(f"{title}: PX4 actuator outputs (actuator_motors)")
        axes[1].plot(px4["motor_t"][wm], fa.thrust_margin(px4["motors"][wm]), label="thrust margin 1 - max u_i")
        if "hover" in px4:
            wh = _window(px4["hover_t"], lo, hi)
            axes[1].plot(px4["hover_t"][wh], px4["hover"][wh], "--", label="hover thrust estimate")
        axes[1].set_ylabel("[0-1]")
        axes[1].set_xlabel("PX4 time since boot [s]")
        for ax in axes:
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        paths["plot_actuators"] = str(_save(plt, fig, out_dir / "actuators.png"))
    return paths


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
