"""``slungload reproduce ch2 --out DIR``: thesis chapter 2 figures and residual-swing metrics.

Writes into ``DIR``:

* ``fig2_3_prv_vs_frequency_ratio.png`` -- PRV (eq. (2.3)) versus ``omega/omega_IS``,
  ``omega = 0.5 rad/s``, ``zeta = zeta_IS = 0``, ZV, ZVD, ZVDD, EI, 2EI, 3EI (Fig. 2.3).
* ``fig2_4_prv_vs_damping.png`` -- PRV versus the true ``zeta`` with ``zeta_IS = 0`` (Fig. 2.4).
* ``fig2_7_rest_to_rest_trajectories.png``, ``fig2_8_rest_to_rest_swing.png`` -- 20 m in
  5 s from rest to rest, unshaped vs ZV vs 2EI, all lasting the same 5 s (sec. 2.3.3).
* ``fig2_9_non_rest_to_rest_trajectories.png``, ``fig2_10_non_rest_to_rest_swing.png`` --
  from the origin at ``v = [-3, 0, 0]`` m/s to ``[20, -15, 0]`` m at ``v = [-2, 3, 0]`` m/s in 10 s.
* ``fig2_11_design_error_swing.png`` -- the same with the shapers designed for
  ``T_d = 1.1354 s`` while the cable stays 0.5 m (``T_d = 1.4192 s``).
* ``metrics.json`` -- flat: residual swing (largest swing angle in the 10 s after
  the maneuver ends) of every run, the same with the exact pendulum as a
  cross-check of the model, ratios shaped/unshaped, insensitivity widths at
  ``V_tol = 0.05``, the periods used; ``thesis_KEY`` and ``diff_KEY`` (ours - thesis) beside
  every value sec. 2.3.3 states (:data:`THESIS_VALUES`), also printed as a table.

The gantry (``sim_bridge.plant.gantry``, eqs. (2.53)-(2.54)) tracks the trajectory
perfectly; ``l = 0.5 m`` and ``g = 9.80 m/s^2`` as in the thesis.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

#: Time simulated after each maneuver's end to measure the residual swing [s].
RESIDUAL_WINDOW_S = 10.0
#: Fig. 2.3 / 2.4 frequency of the second-order system [rad/s].
PRV_OMEGA_RAD_S = 0.5
#: Shaper periods of sec. 2.3.3 [s]: designed-for period of the design-error case.
DESIGN_ERROR_PERIOD_S = 1.1354

RUN_SHAPERS = ("unshaped", "zv", "2ei")
SENSITIVITY_SHAPERS = ("zv", "zvd", "zvdd", "ei", "2ei", "3ei")
WIDTH_SHAPERS = ("zv", "zvd", "zvdd", "zvddd", "ei", "2ei", "3ei")

#: name -> (start (p, v, a), end (p, v, a), duration [s]) of sec. 2.3.3
CASES = {
    "rest_to_rest": (([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
                     ([20.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), 5.0),
    "non_rest_to_rest": (([0.0, 0.0, 0.0], [-3.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
                         ([20.0, -15.0, 0.0], [-2.0, 3.0, 0.0], [0.0, 0.0, 0.0]), 10.0),
}

#: metrics key -> (value the thesis states in sec. 2.3.3, its words); printed and stored beside ours.
THESIS_VALUES = {
    "omega_rad_s": (4.427, "omega = 4.427 1/s"),
    "period_s": (1.4192, "T_d = 1.4192 s"),
    "shaper_duration_zv_s": (0.7096, "ZV: T_s = 0.7096 s"),
    "shaper_duration_2ei_s": (2.1288, "two-hump EI: T_s = 2.1288 s"),
    "safe_min_duration_2ei_s": (4.26, "2EI trajectories safely longer than 4.26 s (2 T_s)"),
    "design_error_period_s": (1.1354, "shapers designed for T_d = 1.1354 s"),
    "rest_to_rest_zv_residual_ratio": (0.25, "roughly fourfold decrease (Fig. 2.8), ZV"),
    "rest_to_rest_2ei_residual_ratio": (0.25, "roughly fourfold decrease (Fig. 2.8), 2EI"),
}


def add_thesis_comparison(metrics: dict) -> list[str]:
    """Store ``thesis_KEY`` and ``diff_KEY`` (ours - thesis) beside each stated value; the printed lines."""
    lines = [f"ch2: {'quantity':32s} {'ours':>10s} {'thesis':>10s} {'diff':>10s}  thesis's words"]
    for key, (value, words) in THESIS_VALUES.items():
        ours = metrics[key]
        metrics[f"thesis_{key}"] = value
        metrics[f"diff_{key}"] = round(ours - value, 10)
        lines.append(f"ch2: {key:32s} {ours:10.4f} {value:10.4f} {ours - value:+10.4f}  {words}")
    return lines


LABELS = {"unshaped": "unshaped", "zv": "ZV", "zvd": "ZVD", "zvdd": "ZVDD", "zvddd": "ZVDDD",
          "ei": "EI", "2ei": "two-hump EI", "3ei": "three-hump EI"}
COLORS = {"unshaped": "tab:gray", "zv": "tab:blue", "zvd": "tab:orange", "zvdd": "tab:green",
          "ei": "tab:purple", "2ei": "tab:red", "3ei": "tab:brown"}


def simulate_case(case: str, kind: str, design_period_s: float, *,
                  cable_length_m: float, g_m_s2: float, model: str = "thesis"):
    """Plan one sec. 2.3.3 maneuver (Algorithm 1) and fly it with the gantry model.

    Parameters
    ----------
    case : key of :data:`CASES`.
    kind : ``"unshaped"`` or a shaper kind.
    design_period_s : T_d the shaper is designed for [s].
    cable_length_m, g_m_s2 : the true pendulum (eqs. (2.53)-(2.55)).
    model : gantry model, ``"thesis"`` or ``"exact"``.

    Returns
    -------
    (ShapedTrajectory, GantryResult)
    """
    from companion.shaping import make_shaper
    from companion.trajectory import plan
    from sim_bridge.plant.gantry import simulate_gantry

    start, end, duration = CASES[case]
    shaper = None if kind == "unshaped" else make_shaper(kind, design_period_s)
    traj = plan(start, end, duration, shaper)
    res = simulate_gantry(traj, duration + RESIDUAL_WINDOW_S, cable_length_m=cable_length_m,
                          g_m_s2=g_m_s2, model=model, breakpoints_s=traj.breakpoints_s,
                          sample_dt_s=0.005)
    return traj, res


def compute(cable_length_m: float | None = None, g_m_s2: float | None = None,
            progress=print) -> tuple[dict, dict]:
    """Run every chapter-2 case and the shaper sensitivity analysis.

    Returns
    -------
    metrics : flat dict for ``metrics.json``.
    runs : ``{(case, kind): (trajectory, gantry result)}`` plus the curve data
        under ``"prv"``, for the figures.
    """
    from companion.pendulum import point_mass_period
    from companion.shaping import insensitivity_width, make_shaper
    from sim_bridge.plant.gantry import THESIS_CABLE_LENGTH_M, THESIS_GRAVITY_M_S2

    l = THESIS_CABLE_LENGTH_M if cable_length_m is None else cable_length_m
    g = THESIS_GRAVITY_M_S2 if g_m_s2 is None else g_m_s2
    period = point_mass_period(l, g)                                   # eq. (2.56)
    metrics: dict = {
        "cable_length_m": l,
        "g_m_s2": g,
        "omega_rad_s": math.sqrt(g / l),                               # eq. (2.55)
        "period_s": period,
        "design_error_period_s": DESIGN_ERROR_PERIOD_S,
        "design_error_frequency_ratio": DESIGN_ERROR_PERIOD_S / period,   # omega / omega_IS
        "residual_window_s": RESIDUAL_WINDOW_S,
        "vtol": 0.05,
    }
    for kind in WIDTH_SHAPERS:
        sh = make_shaper(kind, 2 * math.pi / PRV_OMEGA_RAD_S)
        metrics[f"insensitivity_width_{kind}"] = insensitivity_width(sh, vtol=0.05)
        metrics[f"shaper_duration_{kind}_s"] = make_shaper(kind, period).duration
    metrics["safe_min_duration_2ei_s"] = 2.0 * metrics["shaper_duration_2ei_s"]      # sec. 2.3.3: 2 T_s
    progress(f"ch2: T_d = {period:.4f} s (l = {l} m, g = {g} m/s^2); insensitivity widths "
             + ", ".join(f"{k.upper()} {metrics[f'insensitivity_width_{k}']:.3f}" for k in WIDTH_SHAPERS))

    runs: dict = {}
    plan_runs = [(case, kind, period, case) for case in CASES for kind in RUN_SHAPERS]
    plan_runs += [("non_rest_to_rest", kind, DESIGN_ERROR_PERIOD_S, "design_error")
                  for kind in RUN_SHAPERS]
    for case, kind, td, label in plan_runs:
        t0 = time.perf_counter()
        traj, res = simulate_case(case, kind, td, cable_length_m=l, g_m_s2=g)
        _, exact = simulate_case(case, kind, td, cable_length_m=l, g_m_s2=g, model="exact")
        t_f = traj.duration
        runs[(label, kind)] = (traj, res)
        residual = res.max_swing_deg(t_f)
        metrics[f"{label}_{kind}_residual_swing_deg"] = residual
        metrics[f"{label}_{kind}_max_swing_during_deg"] = res.max_swing_deg(0.0, t_f)
        metrics[f"{label}_{kind}_residual_swing_exact_model_deg"] = exact.max_swing_deg(t_f)
        m = res.t_s <= t_f
        metrics[f"{label}_{kind}_max_speed_m_s"] = float(np.max(np.linalg.norm(res.gantry_velocity_m_s[m], axis=1)))
        metrics[f"{label}_{kind}_max_acceleration_m_s2"] = float(
            np.max(np.linalg.norm(res.gantry_acceleration_m_s2[m], axis=1)))
        progress(f"ch2: {label:17s} {LABELS[kind]:12s} T_d {td:.4f} s: residual swing "
                 f"{residual:7.3f} deg (exact pendulum {metrics[f'{label}_{kind}_residual_swing_exact_model_deg']:7.3f}), "
                 f"max during {metrics[f'{label}_{kind}_max_swing_during_deg']:6.2f} deg "
                 f"[{time.perf_counter() - t0:.2f} s]")
    for label in ("rest_to_rest", "non_rest_to_rest", "design_error"):
        base = metrics[f"{label}_unshaped_residual_swing_deg"]
        for kind in ("zv", "2ei"):
            metrics[f"{label}_{kind}_residual_ratio"] = metrics[f"{label}_{kind}_residual_swing_deg"] / base
    for kind in ("zv", "2ei"):
        metrics[f"design_error_{kind}_residual_vs_no_error"] = (
            metrics[f"design_error_{kind}_residual_swing_deg"]
            / metrics[f"non_rest_to_rest_{kind}_residual_swing_deg"])
    return metrics, runs


# --------------------------------------------------------------------------- figures
def _fig_prv(out: Path) -> list[Path]:
    import matplotlib.pyplot as plt
    from companion.shaping import make_shaper, prv_vs_damping, prv_vs_frequency_ratio

    period = 2 * math.pi / PRV_OMEGA_RAD_S
    ratios = np.linspace(0.0, 2.0, 801)
    zetas = np.linspace(0.0, 0.4, 401)
    paths = []
    for name, x, fn, xlabel, title in (
            ("fig2_3_prv_vs_frequency_ratio.png", ratios,
             lambda sh: prv_vs_frequency_ratio(sh, ratios),
             r"frequency ratio $\omega / \omega_{IS}$ [-]",
             r"PRV vs. frequency error ($\omega$ = 0.5 rad/s, $\zeta = \zeta_{IS}$ = 0) - Fig. 2.3"),
            ("fig2_4_prv_vs_damping.png", zetas,
             lambda sh: prv_vs_damping(sh, zetas),
             r"true damping ratio $\zeta$ [-]",
             r"PRV vs. damping error ($\omega = \omega_{IS}$ = 0.5 rad/s, $\zeta_{IS}$ = 0) - Fig. 2.4")):
        fig, ax = plt.subplots(figsize=(8, 5))
        for kind in SENSITIVITY_SHAPERS:
            sh = make_shaper(kind, period)
            ax.plot(x, 100.0 * fn(sh), label=LABELS[kind], color=COLORS[kind],
                    ls="--" if kind == "3ei" else "-")
        ax.axhline(5.0, color="k", lw=0.8, ls=":", label=r"$V_{tol}$ = 5 %")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("percentage residual vibration [%]")
        ax.set_ylim(0, 100 if name.startswith("fig2_3") else 40)
        ax.set_xlim(x[0], x[-1])
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def _fig_si(out: Path) -> Path:
    """Beyond the thesis: PRV of the SI shaper designed for +-30 % of omega_IS, beside ZV, EI and 2EI."""
    import matplotlib.pyplot as plt
    from companion.shaping import (make_shaper, prv_vs_frequency_ratio, residual_vibration,
                                   specified_insensitivity_shaper)

    period = 2 * math.pi / PRV_OMEGA_RAD_S
    f0 = 1.0 / period
    ratios = np.linspace(0.0, 2.0, 801)
    fig, ax = plt.subplots(figsize=(8, 5))
    for kind in ("zv", "ei", "2ei"):
        sh = make_shaper(kind, period)
        ax.plot(ratios, 100.0 * prv_vs_frequency_ratio(sh, ratios), color=COLORS[kind],
                label=f"{LABELS[kind]} ({sh.duration / period:.2f} T_d)")
    si = specified_insensitivity_shaper((0.7 * f0, 1.3 * f0), vtol=0.05)
    # PRV against the same omega_IS = 2 pi / period as the others (the SI shaper's own period is the range's mean)
    prv = residual_vibration(si, ratios * 2.0 * math.pi / period)
    ax.plot(ratios, 100.0 * prv, color="k", lw=2.0,
            label=f"SI, designed for 0.7-1.3 omega_IS ({si.duration / period:.2f} T_d)")
    ax.axvspan(0.7, 1.3, color="k", alpha=0.07, label="SI design range")
    ax.axhline(5.0, color="k", lw=0.8, ls=":", label=r"$V_{tol}$ = 5 %")
    ax.set_xlabel(r"frequency ratio $\omega / \omega_{IS}$ [-]")
    ax.set_ylabel("percentage residual vibration [%]")
    ax.set_ylim(0, 100)
    ax.set_xlim(0, 2)
    ax.set_title("Specified-insensitivity shaper (beyond the thesis, sec. 2.2.4 ref. [16]) vs. Fig. 2.3's",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "fig_si_prv_vs_frequency_ratio.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _fig_trajectories(out: Path, runs: dict, label: str, name: str, title: str,
                      axes_idx: tuple[int, ...]) -> Path:
    import matplotlib.pyplot as plt

    axis_names = ("north x", "east y", "down z")
    fig, axs = plt.subplots(3, len(axes_idx), figsize=(5.5 * len(axes_idx), 7.5), sharex=True,
                            squeeze=False)
    for kind in RUN_SHAPERS:
        traj, res = runs[(label, kind)]
        m = res.t_s <= traj.duration + 1.0
        t = res.t_s[m]
        for j, ax_i in enumerate(axes_idx):
            for i, (arr, unit) in enumerate(((res.gantry_position_m, "m"),
                                             (res.gantry_velocity_m_s, "m/s"),
                                             (res.gantry_acceleration_m_s2, "m/s$^2$"))):
                axs[i, j].plot(t, arr[m, ax_i], color=COLORS[kind], label=LABELS[kind])
                axs[i, j].set_ylabel(f"{('position', 'velocity', 'acceleration')[i]} {axis_names[ax_i]} [{unit}]")
    t_f = runs[(label, "unshaped")][0].duration
    for ax in axs.ravel():
        ax.axvline(t_f, color="k", lw=0.8, ls=":", label="maneuver end")
        ax.grid(alpha=0.3)
    for j in range(len(axes_idx)):
        axs[-1, j].set_xlabel("time [s]")
    axs[0, 0].legend()
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    p = out / name
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _fig_swing(out: Path, runs: dict, metrics: dict, label: str, name: str, title: str) -> Path:
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(8, 7))
    t_f = runs[(label, "unshaped")][0].duration
    for kind in RUN_SHAPERS:
        _, res = runs[(label, kind)]
        res_deg = metrics[f"{label}_{kind}_residual_swing_deg"]
        ax0.plot(res.t_s, res.swing_angle_deg, color=COLORS[kind], label=LABELS[kind])
        m = res.t_s >= t_f
        ax1.plot(res.t_s[m], res.swing_angle_deg[m], color=COLORS[kind],
                 label=f"{LABELS[kind]}: max {res_deg:.2f} deg")
    for ax in (ax0, ax1):
        ax.axvline(t_f, color="k", lw=0.8, ls=":", label="maneuver end")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("swing angle [deg]")
        ax.grid(alpha=0.3)
    ax0.set_title(title, fontsize=10)
    ax0.legend(loc="upper right", ncol=3)
    ax1.set_title(f"residual swing: the {RESIDUAL_WINDOW_S:g} s after the maneuver ends (t >= {t_f:g} s)",
                  fontsize=10)
    ax1.legend(loc="upper right", ncol=3, fontsize=9)
    ax1.set_xlim(t_f, t_f + RESIDUAL_WINDOW_S)
    top = max(metrics[f"{label}_{kind}_residual_swing_deg"] for kind in RUN_SHAPERS)
    ax1.set_ylim(0.0, 1.45 * top)          # room for the legend above the curves
    ax0.set_ylim(0.0, 1.3 * max(float(np.max(runs[(label, k)][1].swing_angle_deg)) for k in RUN_SHAPERS))
    fig.tight_layout()
    p = out / name
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def write_figures(out: Path, metrics: dict, runs: dict) -> list[Path]:
    """All chapter-2 PNGs (Agg backend)."""
    import matplotlib
    matplotlib.use("Agg")

    td = metrics["period_s"]
    l = metrics["cable_length_m"]
    paths = _fig_prv(out)
    paths.append(_fig_si(out))
    paths.append(_fig_trajectories(
        out, runs, "rest_to_rest", "fig2_7_rest_to_rest_trajectories.png",
        f"Rest-to-rest, 20 m in 5 s, all three lasting 5 s (T_d = {td:.4f} s) - Fig. 2.7", (0,)))
    paths.append(_fig_swing(
        out, runs, metrics, "rest_to_rest", "fig2_8_rest_to_rest_swing.png",
        f"Rest-to-rest swing, gantry model eqs. (2.53)-(2.54), l = {l} m - Fig. 2.8"))
    paths.append(_fig_trajectories(
        out, runs, "non_rest_to_rest", "fig2_9_non_rest_to_rest_trajectories.png",
        "Non-rest-to-rest: v [-3, 0, 0] -> [-2, 3, 0] m/s, reach [20, -15, 0] m in 10 s - Fig. 2.9",
        (0, 1)))
    paths.append(_fig_swing(
        out, runs, metrics, "non_rest_to_rest", "fig2_10_non_rest_to_rest_swing.png",
        f"Non-rest-to-rest swing, shapers designed for T_d = {td:.4f} s, l = {l} m - Fig. 2.10"))
    paths.append(_fig_swing(
        out, runs, metrics, "design_error", "fig2_11_design_error_swing.png",
        f"Non-rest-to-rest swing, design error: shapers for T_d = {DESIGN_ERROR_PERIOD_S} s, "
        f"true T_d = {td:.4f} s (l = {l} m) - Fig. 2.11"))
    return paths


def run(args: argparse.Namespace) -> int:
    """Entry point of ``slungload reproduce ch2`` (``args.out``, ``args.no_plots``)."""
    from companion.flightlog import write_json

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    metrics, runs = compute()
    if not getattr(args, "no_plots", False):
        for p in write_figures(out, metrics, runs):
            print(f"ch2: wrote {p}")
    comparison = add_thesis_comparison(metrics)
    metrics["wall_time_s"] = time.perf_counter() - t0
    path = write_json(out / "metrics.json", metrics)
    print(f"ch2: wrote {path} ({len(metrics)} metrics) in {metrics['wall_time_s']:.1f} s")
    print("ch2: residual swing ratio shaped/unshaped: rest-to-rest ZV "
          f"{metrics['rest_to_rest_zv_residual_ratio']:.3f}, 2EI {metrics['rest_to_rest_2ei_residual_ratio']:.3f}; "
          f"non-rest-to-rest ZV {metrics['non_rest_to_rest_zv_residual_ratio']:.3f}, "
          f"2EI {metrics['non_rest_to_rest_2ei_residual_ratio']:.3f}; design error / no error: "
          f"ZV {metrics['design_error_zv_residual_vs_no_error']:.2f}, "
          f"2EI {metrics['design_error_2ei_residual_vs_no_error']:.2f}")
    print("\n".join(comparison))
    return 0
