"""PNG figures of closed-loop runs in the style of thesis Figs. 3.5-3.15.

Each function takes ``histories``: a mapping ``controller label -> history``
(history columns as written by ``sim_bridge.sim.scenario.simulate``), draws one
line per controller and writes ``path``. The swing-angle figure adds Controller
C's predicted swing as "Reference" (Fig. 3.8). Matplotlib runs headless (Agg).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

_STYLE = {"A": "tab:blue", "B": "tab:orange", "C": "tab:green", "D": "tab:red", "E": "tab:purple"}


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=110)
    return plt, fig, ax


def _finish(plt, fig, ax, path, xlabel, ylabel, title):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _save(plt, fig, path)


def _save(plt, fig, path):
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _label(c):
    return f"Controller {c}" if len(str(c)) == 1 else str(c)


def plot_swing_angle(histories: Mapping[str, Mapping[str, np.ndarray]], path, title="Swing angle",
                     reference_from: str = "C", reference_label: str = "Reference"):
    """Swing angle of eq. (3.49) [deg] vs time, with the predicted swing of controller
    ``reference_from`` dashed (C's in Figs. 3.5 / 3.8 / 3.12, D's eq. (4.23) in ch. 4)."""
    plt, fig, ax = _figure()
    for c, h in histories.items():
        ax.plot(h["t_s"], h["swing_angle_deg"], color=_STYLE.get(c), label=_label(c))
    ref = histories.get(reference_from)
    if ref is not None and np.any(ref["ref_swing_angle_deg"] > 0):
        ax.plot(ref["t_s"], ref["ref_swing_angle_deg"], "k--", lw=1.0, label=reference_label)
    ax.axhline(3.0, color="grey", lw=0.5, label="3 deg (time-to-damp threshold)")
    return _finish(plt, fig, ax, path, "time (s)", "swing angle (deg)", title)


def plot_xy_error(histories, path, title="XY trajectory tracking error"):
    """Magnitude of the XY tracking error [m] vs time (Figs. 3.6, 3.9, 3.13)."""
    plt, fig, ax = _figure()
    for c, h in histories.items():
        ax.plot(h["t_s"], h["xy_error_m"], color=_STYLE.get(c), label=_label(c))
    return _finish(plt, fig, ax, path, "time (s)", "XY error (m)", title)


def plot_top_view(histories, path, title="Top view of the quadrotor motion"):
    """North-east path of the quadrotor and the reference (Figs. 3.7, 3.11); east to the right."""
    plt, fig, ax = _figure()
    first = next(iter(histories.values()))
    ax.plot(first["ref_y_m"], first["ref_x_m"], "k--", lw=1.0, label="Desired")
    for c, h in histories.items():
        ax.plot(h["quad_y_m"], h["quad_x_m"], color=_STYLE.get(c), label=_label(c))
    ax.set_aspect("equal", adjustable="datalim")
    return _finish(plt, fig, ax, path, "east y (m)", "north x (m)", title)


def plot_oscillation_force(histories, path, title="Oscillation feedback force |k_oscil f_oscil|"):
    """|k^oscil f^oscil| [N] vs time (Figs. 3.10, 3.14)."""
    plt, fig, ax = _figure()
    for c, h in histories.items():
        f = np.sqrt(sum(h[f"f_oscil_{i}_N"] ** 2 for i in range(3)))
        ax.plot(h["t_s"], f, color=_STYLE.get(c), label=_label(c))
    return _finish(plt, fig, ax, path, "time (s)", "force (N)", title)


def plot_position_force(histories, path, title="Position feedback force |k_path f_path| (XY)"):
    """XY magnitude of k^path f^path [N] vs time (Fig. 3.15)."""
    plt, fig, ax = _figure()
    for c, h in histories.items():
        f = np.hypot(h["f_path_0_N"], h["f_path_1_N"])
        ax.plot(h["t_s"], f, color=_STYLE.get(c), label=_label(c))
    return _finish(plt, fig, ax, path, "time (s)", "force (N)", title)


def plot_motor_thrusts(history, path, title="Motor thrusts"):
    """Per-motor thrust k_t Omega^2 [N] of one run (eq. (3.46))."""
    plt, fig, ax = _figure()
    for i in range(4):
        ax.plot(history["t_s"], history[f"motor_thrust_{i}_N"], lw=0.8, label=f"motor {i}")
    return _finish(plt, fig, ax, path, "time (s)", "thrust (N)", title)


def plot_motor_thrust_comparison(histories, path, title="Motor thrust forces"):
    """Per-motor thrust [N] of several runs, one panel per motor (Figs. 4.3, 4.7, 4.11)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, sharey=True, dpi=110)
    for i, ax in enumerate(axes.ravel()):
        for c, h in histories.items():
            ax.plot(h["t_s"], h[f"motor_thrust_{i}_N"], color=_STYLE.get(c), lw=1, label=_label(c))
        ax.set_title(f"motor {i}", fontsize=9)
        ax.set_ylabel("thrust (N)")
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(plt, fig, path)


def plot_all(histories, out_dir, scenario_name: str = "") -> list[Path]:
    """All figures of a run (or a comparison of runs) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    pre = f"{scenario_name}: " if scenario_name else ""
    paths = [
        plot_swing_angle(histories, out / "swing_angle.png", pre + "swing angle"),
        plot_xy_error(histories, out / "xy_error.png", pre + "XY tracking error"),
        plot_top_view(histories, out / "top_view.png", pre + "top view"),
        plot_oscillation_force(histories, out / "oscillation_force.png", pre + "oscillation force"),
        plot_position_force(histories, out / "position_force.png", pre + "position force"),
    ]
    for c, h in histories.items():
        name = "motor_thrusts.png" if len(histories) == 1 else f"motor_thrusts_{c}.png"
        paths.append(plot_motor_thrusts(h, out / name, f"{pre}motor thrusts, {_label(c)}"))
    return paths


def plot_camera_estimate(history, path, title="payload swing from the camera"):
    """Swing angle from the camera estimate (eqs. (5.1)-(5.10)) against the true one where known,
    with the ticks of no frame for more than ``max_stale_s`` shaded (Controller A behaviour)."""
    plt, fig, ax = _figure()
    t = history["t_s"]
    if np.any(np.isfinite(history.get("payload_x_m", np.array([np.nan])))):
        ax.plot(t, history["swing_angle_deg"], label="true (evaluation channel)")
    ax.plot(t, history["swing_angle_est_deg"], "--", label="camera estimate, eqs. (5.1)-(5.10)")
    lost = history["camera_ok"] < 0.5
    if lost.any():
        ax.fill_between(t, 0, 1, where=lost, transform=ax.get_xaxis_transform(), alpha=0.15, color="red",
                        label="no frame for > max_stale_s (Controller A behaviour)")
    return _finish(plt, fig, ax, path, "time (s)", "swing angle (deg)", title)


def plot_flight(history, out_dir, label: str = "C", title: str = "") -> dict[str, Path]:
    """The figures of one offboard flight (``slungload fly`` / ``hitl``): swing, XY error, top view,
    oscillation force (when a controller ran on the companion) and the camera estimate."""
    out_dir = Path(out_dir)
    hs = {label: history}
    pre = f"{title}: " if title else ""
    paths: dict[str, Path] = {
        "plot_swing": plot_swing_angle(hs, out_dir / "swing_angle.png", pre + "swing angle"),
        "plot_xy_error": plot_xy_error(hs, out_dir / "xy_error.png", pre + "XY tracking error"),
        "plot_top_view": plot_top_view(hs, out_dir / "top_view.png", pre + "top view"),
    }
    if "f_oscil_0_N" in history:
        paths["plot_oscillation_force"] = plot_oscillation_force(
            hs, out_dir / "oscillation_force.png", pre + "oscillation force")
    paths["plot_camera"] = plot_camera_estimate(history, out_dir / "camera_estimate.png",
                                                pre + "payload swing from the camera")
    return paths
