"""``slungload reproduce table3.3|table3.4 --out DIR [--jobs N]``: the sweeps of thesis sec. 3.4.4.

Both tables replay Simulation 1 (hold position, payload measurement noise,
model mismatch 0.9) with Controllers A and C for several vehicles:

* Table 3.3: unstretched cable length l0 in {0.2, 0.4, 0.6, 0.8, 1, 1.4, 1.8, 2} m,
  payload relative velocity [v, 0, 0] with 0.5 v^2 = g l0;
* Table 3.4: payload mass m_p in {0.3, 0.4, 0.8, 1.1, 1.35} kg, l0 = 1 m,
  0.5 m_p v^2 = 5 J.

Metrics: maximum swing angle (eq. (3.49)), maximum quadrotor displacement along
x, time to damp the swing to +-3 deg. The thesis evaluated its control law
inside ode15s, i.e. in continuous time. A sampled (zero-order-hold) controller
converges to it as the rate rises; ``TABLE_RATE_HZ`` = 400 Hz (every stage) is
the lowest rate tried (100, 200, 250, 333, 400, 500, 1000 Hz) at which every
entry of both tables is within 5 % (worst 4.6 %: Controller C's displacement
at m_p = 0.3 kg; 500 Hz: 3.6 %, 1 kHz: 1.7 %). At 100 Hz Controller C is
unstable at l0 = 0.4 m and m_p = 0.3 kg: the sampling takes damping out of an
attitude mode that Table 3.2's gains and the oscillation controller already
leave lightly damped (docs/controllers.md, "Tables 3.3 and 3.4", has the
evidence). ``--rate-hz`` overrides. Cases run in a local process pool.

Outputs in ``--out``: ``table3_3.csv`` / ``table3_4.csv`` (our values and the
thesis's, relative differences) and ``.md`` (Markdown, ours beside thesis).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import math
import os
import sys
import time
from pathlib import Path

TABLE_RATE_HZ = 400.0     # lowest rate reproducing Tables 3.3/3.4 within 5 % (module docstring)
DURATION_S = 16.0

#: Thesis Table 3.3: l0 -> (v, swing A, swing C, disp A, disp C, damp A, damp C); None = "Unstable"
THESIS_3_3 = {
    0.2: (1.98, 65, None, 0.171, None, 4.94, None),
    0.4: (2.8, 69, 63, 0.255, 0.383, 6.62, 2.365),
    0.6: (3.429, 71, 64, 0.315, 0.486, 7.3, 2.845),
    0.8: (3.96, 72, 66, 0.36, 0.558, 7.61, 3.225),
    1.0: (4.427, 73, 67, 0.393, 0.608, 8.435, 2.99),
    1.4: (5.238, 74, 68, 0.438, 0.669, 9.11, 4.645),
    1.8: (5.94, 75, 69, 0.464, 0.702, 10.565, 5.81),
    2.0: (6.261, 75, 70, 0.473, 0.712, 11.315, 7.53),
}
#: Thesis Table 3.4: m_p -> same layout
THESIS_3_4 = {
    0.3: (5.774, 102, 92, 0.342, 0.458, 11.81, 4.805),
    0.4: (5.0, 83, 77, 0.425, 0.635, 8.55, 3.685),
    0.8: (3.536, 52, 47, 0.599, 0.756, 4.27, 3.17),
    1.1: (3.015, 42, 38, 0.664, 0.781, 3.25, 3.16),
    1.35: (2.722, 37, 33, 0.7, 0.793, 3.135, 3.135),
}
#: sweep value whose swing history is plotted: Fig. 3.16 (0.6 m cable), Fig. 3.17 (1.35 kg payload)
FIGURE_KEYS = {"table3.3": 0.6, "table3.4": 1.35}
#: (metric key, label, decimals shown, index in the THESIS_* rows)
METRICS = (("max_swing_deg", "Max swing angle (deg)", 1, 1),
           ("max_quad_displacement_m", "Max quad displacement (m)", 3, 3),
           ("time_to_damp_3deg_s", "Time to dampen to +-3 deg (s)", 3, 5))


def cases(target: str) -> list[dict]:
    """Sweep cases of ``target`` ('table3.3' or 'table3.4'), each {target, key, l0, m_p, v, controller}."""
    out = []
    if target == "table3.3":
        from sim_bridge.sim.scenario import Scenario
        g = Scenario.load("sim1").vehicle().gravity_m_s2     # the scenario's g (9.8, as the thesis's v column)
        for l0 in THESIS_3_3:
            v = math.sqrt(2.0 * g * l0)                        # 0.5 v^2 = g l0 (sec. 3.4.4)
            out += [{"target": target, "key": l0, "l0": l0, "m_p": 0.4, "v": v, "controller": c} for c in "AC"]
    elif target == "table3.4":
        for mp in THESIS_3_4:
            v = math.sqrt(10.0 / mp)
            out += [{"target": target, "key": mp, "l0": 1.0, "m_p": mp, "v": v, "controller": c} for c in "AC"]
    else:
        raise ValueError(f"target must be table3.3 or table3.4, got {target!r}")
    return out


def case_scenario(case: dict, rate_hz: float = TABLE_RATE_HZ):
    """The Simulation-1 scenario of one sweep case."""
    from sim_bridge.sim.scenario import Scenario

    sc = Scenario.load("sim1").replace(name=f"{case['target']}:{case['key']}", duration_s=DURATION_S,
                                       controller_rate_hz=rate_hz,
                                       record_rate_hz=max(200.0, rate_hz) if rate_hz <= 1000 else 1000.0)
    return sc.with_vehicle(cable_length_m=case["l0"], payload_mass_kg=case["m_p"]).replace(
        payload_relative_velocity_m_s=(case["v"], 0.0, 0.0))


def run_case(case: dict, rate_hz: float = TABLE_RATE_HZ) -> dict:
    """Simulate one case; returns the case plus its metrics."""
    from sim_bridge.sim.scenario import simulate

    res = simulate(case_scenario(case, rate_hz), case["controller"])
    out = {**case, **res.metrics, "error": res.error}
    if case["key"] == FIGURE_KEYS.get(case["target"]):
        out["history"] = {k: res.history[k] for k in ("t_s", "swing_angle_deg", "ref_swing_angle_deg",
                                                       "xy_error_m", "quad_x_m", "quad_y_m", "ref_x_m",
                                                       "ref_y_m", "f_oscil_0_N", "f_oscil_1_N", "f_oscil_2_N",
                                                       "f_path_0_N", "f_path_1_N", "f_path_2_N")}
    return out


def thesis_value(target: str, key: float, metric_index: int, controller: str):
    row = (THESIS_3_3 if target == "table3.3" else THESIS_3_4)[key]
    return row[metric_index + (0 if controller == "A" else 1)]


def _bar(done: int, total: int, t0: float) -> None:
    width = 30
    fill = int(width * done / total)
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{total} cases, {time.time() - t0:5.1f} s")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def run_sweep(target: str, jobs: int | None = None, rate_hz: float = TABLE_RATE_HZ,
              progress: bool = True) -> list[dict]:
    """Run all cases of ``target`` in a process pool; results in case order."""
    cs = cases(target)
    jobs = jobs or os.cpu_count() or 1
    t0 = time.time()
    results: list[dict | None] = [None] * len(cs)
    if jobs == 1:
        for i, c in enumerate(cs):
            results[i] = run_case(c, rate_hz)
            if progress:
                _bar(i + 1, len(cs), t0)
    else:
        with cf.ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(run_case, c, rate_hz): i for i, c in enumerate(cs)}
            for n, f in enumerate(cf.as_completed(futs), start=1):
                results[futs[f]] = f.result()
                if progress:
                    _bar(n, len(cs), t0)
    return results  # type: ignore[return-value]


def _fmt(v, digits):
    if v is None:
        return "Unstable"
    return f"{v:.{digits}f}"


def table_rows(target: str, results: list[dict]) -> list[dict]:
    """One row per sweep value: ours and the thesis's for A and C, with relative differences."""
    by = {(r["key"], r["controller"]): r for r in results}
    rows = []
    keys = list(THESIS_3_3 if target == "table3.3" else THESIS_3_4)
    for key in keys:
        row = {"l0_m" if target == "table3.3" else "m_p_kg": key, "v_m_s": by[(key, "A")]["v"]}
        for name, _, _, idx in METRICS:
            for c in "AC":
                r = by[(key, c)]
                ours = r[name] if r["stable"] else None
                th = thesis_value(target, key, idx, c)
                row[f"{name}_{c}"] = ours
                row[f"thesis_{name}_{c}"] = th
                if ours is not None and th is not None:
                    row[f"rel_diff_{name}_{c}"] = (ours - th) / th
                else:
                    row[f"rel_diff_{name}_{c}"] = 0.0 if (ours is None and th is None) else None
        rows.append(row)
    return rows


def write_outputs(target: str, rows: list[dict], out: Path, rate_hz: float) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    stem = target.replace(".", "_")
    csv_path = out / f"{stem}.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: ("unstable" if v is None else v) for k, v in r.items()})
    first = "l0_m" if target == "table3.3" else "m_p_kg"
    title = ("Table 3.3: cable length analysis" if target == "table3.3" else "Table 3.4: mass robustness analysis")
    lines = [f"# {title} (ours / thesis)", "",
             f"Simulation 1 replayed, controller at {rate_hz:g} Hz, plant RK4 (steps <= 1 ms), noise as Sim 1, "
             "model scale 0.9. Each cell: ours / thesis.", "",
             f"| {'l0 (m)' if first == 'l0_m' else 'm_p (kg)'} | v (m/s) | swing A (deg) | swing C (deg) "
             "| disp A (m) | disp C (m) | damp A (s) | damp C (s) |",
             "|---|---|---|---|---|---|---|---|"]
    worst = 0.0
    for r in rows:
        cells = [f"{r[first]:g}", f"{r['v_m_s']:.3f}"]
        for name, _, digits, _ in METRICS:
            for c in "AC":
                d = digits
                cells.append(f"{_fmt(r[f'{name}_{c}'], d)} / {_fmt(r[f'thesis_{name}_{c}'], d)}")
                rd = r[f"rel_diff_{name}_{c}"]
                worst = max(worst, abs(rd) if rd is not None else math.inf)
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Largest relative difference from the thesis: "
              f"{'a stability mismatch' if math.isinf(worst) else f'{100 * worst:.1f} %'}."]
    md_path = out / f"{stem}.md"
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path


def run(args: argparse.Namespace) -> int:
    target = args.target
    out = Path(args.out)
    rate = float(getattr(args, "rate_hz", None) or TABLE_RATE_HZ)
    print(f"[reproduce] {target}: {len(cases(target))} closed-loop runs of {DURATION_S:g} s, "
          f"controller at {rate:g} Hz", file=sys.stderr)
    results = run_sweep(target, jobs=getattr(args, "jobs", None), rate_hz=rate)
    rows = table_rows(target, results)
    csv_path, md_path = write_outputs(target, rows, out, rate)
    if not getattr(args, "no_plots", False):
        from companion.plots import plot_swing_angle
        hist = {r["controller"]: r["history"] for r in results if "history" in r}
        if hist:
            key = FIGURE_KEYS[target]
            fig = "fig3_16" if target == "table3.3" else "fig3_17"
            what = f"{key:g} m cable" if target == "table3.3" else f"{key:g} kg payload"
            plot_swing_angle(hist, out / f"{fig}_swing_angle.png", f"{what}: swing angle (thesis Fig. "
                             f"{'3.16' if target == 'table3.3' else '3.17'})")
    print(md_path.read_text())
    print(f"wrote {csv_path} and {md_path}", file=sys.stderr)
    return 0
