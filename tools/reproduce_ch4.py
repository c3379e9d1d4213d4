"""``slungload reproduce ch4 --out DIR [--jobs N] [--no-plots]``: thesis sec. 4.3 and its open items.

Main part (Figs. 4.1-4.11): Sims 4, 5, 6 (built-in scenarios, noise off) with
Controllers C, D and E on the sec. 3.2 plant, all at 100 Hz. Writes per run a
history CSV (``sim4_D.csv`` ...), one figure set per simulation (top view,
swing angle, XY tracking error, motor thrusts), ``table_ch4.md`` and the
acceptance checks of sec. 4.3 in ``metrics.json``.

Studies (the thesis's open items, sec. 4.2.4 and 4.3), written to
``studies.md`` and into ``metrics.json``:

* prediction/control horizons N in {10, 20, 40} x M in {1, 3, 5}, Controller D, Sims 5 and 6;
* the optional altitude integral (the thesis's MPC sinks slightly), D, Sims 4-6;
* the input-rate bound from a motor time constant tau (min-to-max in tau, not 1 s),
  tau in {0.0125, 0.025} s, D and E, Sims 4-6;
* Sim 3's maneuver (sec. 3.4.3, noise off as in ch. 4) with C, D, E, and with D
  without the yaw governor (the thesis's formulation), with noise, at N = 40 and
  with the tau = 0.025 s rate bound.

Runs execute in a local process pool (``--jobs``, default: all cores).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import itertools
import os
import time
from pathlib import Path

import numpy as np

SIMS = ("sim4", "sim5", "sim6")
#: acceptance check -> what sec. 4.3 says (it gives no numbers for Sims 4-6, only these statements)
THESIS_STATEMENTS = {
    "sim4_D_equals_E": "Figs. 4.1-4.3: D and E identical (no motion requested)",
    "sim4_C_damps_faster_than_D": "Fig. 4.1: C dampens the disturbance faster than either MPC",
    "sim5_max_error_D_lt_C_lt_E": "Fig. 4.6: D lower error than C, E much larger",
    "sim6_mean_error_D_lowest": "Fig. 4.10: D better than C through most of the run, E higher",
    "mpc_thrust_bounds_and_rate_ok": "sec. 4.2: D and E respect thrust bounds and input-rate limit",
}
CONTROLLERS = ("C", "D", "E")
HORIZONS = (10, 20, 40)
CONTROL_HORIZONS = (1, 3, 5)
TAUS_S = (0.0125, 0.025)


def _rate_from_tau(tau_s: float) -> float:
    from companion.params import VehicleParams
    v = VehicleParams.from_toml()
    return (v.thrust_max_N - v.thrust_min_N) / tau_s


def run_case(case: dict) -> dict:
    """One closed-loop run -> summary metrics (and the history if ``keep_history``)."""
    from sim_bridge.sim.scenario import Scenario, builtin_path, simulate

    sc = Scenario.from_toml(builtin_path(case["sim"]))
    opts = dict(case.get("options") or {})
    res = simulate(sc, case["controller"], noise=case.get("noise"), controller_options=opts or None)
    h = res.history
    m = dict(res.metrics)
    xy = np.asarray(h["xy_error_m"], dtype=float)
    m["mean_xy_error_m"] = float(np.nanmean(xy)) if xy.size else float("nan")
    m["final_altitude_error_m"] = float(h["quad_z_m"][-1] - h["ref_z_m"][-1])
    m["error"] = res.error
    out = {"case": case, "metrics": m}
    if case.get("keep_history"):
        out["history"] = h
    return out


def _pool_map(cases: list[dict], jobs: int | None, label: str) -> list[dict]:
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    results: list[dict | None] = [None] * len(cases)
    t0 = time.perf_counter()
    if jobs == 1:
        for i, c in enumerate(cases):
            results[i] = run_case(c)
            print(f"ch4: {label} {i + 1}/{len(cases)} ({time.perf_counter() - t0:.0f} s)", flush=True)
    else:
        with cf.ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(run_case, c): i for i, c in enumerate(cases)}
            for n, f in enumerate(cf.as_completed(futs), 1):
                results[futs[f]] = f.result()
                print(f"ch4: {label} {n}/{len(cases)} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return results  # type: ignore[return-value]


def main_cases() -> list[dict]:
    return [{"sim": s, "controller": c, "keep_history": True} for s in SIMS for c in CONTROLLERS]


def study_cases() -> list[dict]:
    cases = []
    for sim, (n, m) in itertools.product(("sim5", "sim6"), itertools.product(HORIZONS, CONTROL_HORIZONS)):
        cases.append({"study": "horizons", "sim": sim, "controller": "D",
                      "options": {"horizon": n, "control_horizon": m}, "label": f"N={n} M={m}"})
    for sim in SIMS:
        cases.append({"study": "altitude_integral", "sim": sim, "controller": "D",
                      "options": {"altitude_integral": True}, "label": "integral on"})
    rates = {tau: _rate_from_tau(tau) for tau in TAUS_S}
    for sim, ctrl, tau in itertools.product(SIMS, ("D", "E"), TAUS_S):
        cases.append({"study": "motor_tau_rate", "sim": sim, "controller": ctrl,
                      "options": {"thrust_rate_limit_N_per_s": rates[tau]}, "label": f"tau={tau:g} s"})
    for ctrl in CONTROLLERS:
        cases.append({"study": "sim3", "sim": "sim3", "controller": ctrl, "noise": False, "label": "default"})
    cases.append({"study": "sim3", "sim": "sim3", "controller": "D", "noise": False,
                  "options": {"yaw_error_limit_rad": None}, "label": "no yaw governor"})
    cases.append({"study": "sim3", "sim": "sim3", "controller": "D", "noise": True, "label": "noise on"})
    cases.append({"study": "sim3", "sim": "sim3", "controller": "D", "noise": False,
                  "options": {"horizon": 40}, "label": "N=40 M=3"})
    cases.append({"study": "sim3", "sim": "sim3", "controller": "D", "noise": False,
                  "options": {"thrust_rate_limit_N_per_s": rates[0.025]}, "label": "tau=0.025 s"})
    return cases


def _fmt(v, d=3):
    if v is None:
        return "never"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    text = f"{v:.{d}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text      # no "-0.000"


def _write_figures(out: Path, main: dict) -> list[Path]:
    """Figs. 4.1-4.11 through the shared thesis-style plots of ``companion.plots``."""
    from companion import plots

    figs = {"sim4": ("4.1", "4.2", "4.3", None), "sim5": ("4.5", "4.6", "4.7", "4.4"),
            "sim6": ("4.9", "4.10", "4.11", "4.8")}
    paths = []
    for sim in SIMS:
        f_sw, f_err, f_thr, f_top = figs[sim]
        runs = {c: main[(sim, c)]["history"] for c in CONTROLLERS}
        if f_top:
            paths.append(plots.plot_top_view(runs, out / f"{sim}_top_view.png",
                                             f"{sim}: top view of quadrotor motion (Fig. {f_top})"))
        paths.append(plots.plot_swing_angle(runs, out / f"{sim}_swing_angle.png",
                                            f"{sim}: swing angle, eq. (3.49) (Fig. {f_sw})",
                                            reference_from="D", reference_label="reference (D, eq. 4.23)"))
        paths.append(plots.plot_xy_error(runs, out / f"{sim}_xy_error.png",
                                         f"{sim}: quadrotor XY tracking error magnitude (Fig. {f_err})"))
        paths.append(plots.plot_motor_thrust_comparison(runs, out / f"{sim}_motor_thrust.png",
                                                        f"{sim}: motor thrust forces (Fig. {f_thr})"))
    return paths


def _rate_check(h, vehicle, rate_hz):
    f = np.column_stack([vehicle.k_t_N_per_rpm2 * h[f"rpm_cmd_{i}"] ** 2 for i in range(4)])
    du = (vehicle.thrust_max_N - vehicle.thrust_min_N) / rate_hz
    ok_bounds = bool(f.min() >= vehicle.thrust_min_N * (1 - 1e-12) and f.max() <= vehicle.thrust_max_N * (1 + 1e-12))
    max_rate = float(np.max(np.abs(np.diff(f, axis=0))))
    return ok_bounds, max_rate <= du * (1 + 1e-9), max_rate / du


def run(args: argparse.Namespace) -> int:
    """Entry point of ``slungload reproduce ch4`` (``args.out``, ``args.jobs``, ``args.no_plots``)."""
    from companion.flightlog import write_json

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = getattr(args, "jobs", None)
    main_res = _pool_map(main_cases(), jobs, "Sims 4-6")
    main = {(r["case"]["sim"], r["case"]["controller"]): r for r in main_res}
    metrics: dict = {}
    lines = _main_table(out, main, metrics)
    acc = _acceptance(main, metrics)
    for k, v in acc.items():
        metrics[f"acceptance_{k}"] = bool(v)
    lines += ["", "## Acceptance (sec. 4.3): ours beside the thesis's statements", "",
              "Sec. 4.3 states no numbers for Sims 4-6 (its results are Figs. 4.1-4.11); these are its "
              "statements, each checked on our runs.", "",
              "| check | ours | thesis |", "|---|---|---|"]
    lines += [f"| {k} | {_fmt(bool(v))} | {THESIS_STATEMENTS[k]} |" for k, v in acc.items()]
    (out / "table_ch4.md").write_text("\n".join(lines) + "\n")
    if not getattr(args, "no_plots", False):
        for p in _write_figures(out, main):
            print(f"ch4: wrote {p}")

    studies = _pool_map(study_cases(), jobs, "studies")
    (out / "studies.md").write_text("\n".join(_studies_table(studies, metrics)) + "\n")
    metrics["wall_time_s"] = time.perf_counter() - t0
    path = write_json(out / "metrics.json", metrics)
    print(f"ch4: wrote {out / 'table_ch4.md'}, {out / 'studies.md'}, {path} in {metrics['wall_time_s']:.0f} s")
    for k, v in acc.items():
        print(f"ch4: acceptance {k}: {'yes' if v else 'NO'} (thesis: {THESIS_STATEMENTS[k]})")
    return 0 if all(acc.values()) else 1


def _main_table(out: Path, main: dict, metrics: dict) -> list[str]:
    """Sims 4-6 x C, D, E: each run's history CSV, its metrics (with the MPC's thrust-bound and input-rate
    checks of sec. 4.2) into ``metrics``, and the lines of table_ch4.md's table."""
    from companion.flightlog import write_history_csv
    from sim_bridge.sim.scenario import Scenario, builtin_path

    lines = ["# Thesis sec. 4.3: Sims 4-6, Controllers C, D, E (100 Hz, no noise)", "",
             "| sim | ctrl | max XY err (m) | mean XY err (m) | max swing (deg) | damp to 3 deg (s) "
             "| final z err (m) | max thrust rate / bound |",
             "|---|---|---|---|---|---|---|---|"]
    for (sim, ctrl), r in main.items():
        m = r["metrics"]
        write_history_csv(out / f"{sim}_{ctrl}.csv", r["history"])
        for k in ("max_xy_error_m", "mean_xy_error_m", "rms_xy_error_m", "max_swing_deg", "time_to_damp_3deg_s",
                  "final_altitude_error_m", "motor_saturation_fraction", "stable"):
            metrics[f"{sim}_{ctrl}_{k}"] = m.get(k)
        rate_ratio = float("nan")
        if ctrl in ("D", "E"):
            sc = Scenario.from_toml(builtin_path(sim))
            okb, okr, rate_ratio = _rate_check(r["history"], sc.vehicle(), sc.controller_rate_hz)
            metrics[f"{sim}_{ctrl}_thrust_within_bounds"] = okb
            metrics[f"{sim}_{ctrl}_thrust_rate_within_limit"] = okr
            metrics[f"{sim}_{ctrl}_max_thrust_rate_over_limit"] = rate_ratio
        lines.append(f"| {sim} | {ctrl} | {_fmt(m['max_xy_error_m'])} | {_fmt(m['mean_xy_error_m'])} | "
                     f"{_fmt(m['max_swing_deg'], 1)} | {_fmt(m['time_to_damp_3deg_s'], 2)} | "
                     f"{_fmt(m['final_altitude_error_m'])} | {_fmt(rate_ratio, 3) if ctrl != 'C' else '-'} |")
    return lines


def _acceptance(main: dict, metrics: dict) -> dict[str, bool]:
    """The statements of sec. 4.3 (:data:`THESIS_STATEMENTS`), each checked on our runs."""
    def m(sim, ctrl, key):
        return main[(sim, ctrl)]["metrics"][key]

    h4d, h4e = main[("sim4", "D")]["history"], main[("sim4", "E")]["history"]
    return {
        "sim4_D_equals_E": all(np.array_equal(h4d[k], h4e[k], equal_nan=True) for k in h4d),
        "sim4_C_damps_faster_than_D": (m("sim4", "C", "time_to_damp_3deg_s") or 1e9)
        < (m("sim4", "D", "time_to_damp_3deg_s") or 1e9),
        "sim5_max_error_D_lt_C_lt_E": m("sim5", "D", "max_xy_error_m")
        < m("sim5", "C", "max_xy_error_m") < m("sim5", "E", "max_xy_error_m"),
        "sim6_mean_error_D_lowest": m("sim6", "D", "mean_xy_error_m")
        < min(m("sim6", "C", "mean_xy_error_m"), m("sim6", "E", "mean_xy_error_m")),
        "mpc_thrust_bounds_and_rate_ok": all(metrics[f"{s}_{c}_thrust_within_bounds"]
                                             and metrics[f"{s}_{c}_thrust_rate_within_limit"]
                                             for s in SIMS for c in ("D", "E")),
    }


#: the studies of studies.md, in order: study key -> section title
STUDY_TITLES = (("horizons", "Prediction horizon N x control horizon M"),
                ("altitude_integral", "Altitude integral (option)"),
                ("motor_tau_rate", "Input-rate bound from a motor time constant (f_min to f_max in tau)"),
                ("sim3", "Sim 3's maneuver (sec. 3.4.3, noise off)"))


def _studies_table(studies: list[dict], metrics: dict) -> list[str]:
    """studies.md's lines, one table per study; each case's metrics into ``metrics`` (tagged by case)."""
    sl = ["# Chapter 4 open items (Controller D unless stated; 100 Hz, no noise)", ""]
    for study, title in STUDY_TITLES:
        sl += [f"## {title}", "", "| sim | ctrl | case | stable | max XY err (m) | mean XY err (m) | "
               "max swing (deg) | damp to 3 deg (s) | final z err (m) |", "|---|---|---|---|---|---|---|---|---|"]
        for r in studies:
            c, m = r["case"], r["metrics"]
            if c["study"] != study:
                continue
            tag = f"{study}_{c['sim']}_{c['controller']}_{c['label'].replace(' ', '_').replace('=', '')}"
            for k in ("stable", "max_xy_error_m", "mean_xy_error_m", "max_swing_deg", "time_to_damp_3deg_s",
                      "final_altitude_error_m"):
                metrics[f"{tag}_{k}"] = m.get(k)
            sl.append(f"| {c['sim']} | {c['controller']} | {c['label']} | {_fmt(bool(m['stable']))} | "
                      f"{_fmt(m['max_xy_error_m'])} | {_fmt(m['mean_xy_error_m'])} | {_fmt(m['max_swing_deg'], 1)} | "
                      f"{_fmt(m['time_to_damp_3deg_s'], 2)} | {_fmt(m['final_altitude_error_m'])} |")
        sl.append("")
    return sl
