"""Convergence of the in-flight swing-frequency estimator over cable lengths and payload masses.

``python -m tools.swing_frequency_table [--out DIR] [--quick]`` flies the thesis's
Simulation 1 disturbance (sec. 3.4.3: the payload kicked relative to a hovering
quadrotor, here at 1.5 m/s) in closed loop with the plant of eqs. (3.5)-(3.19),
for each cable length and payload mass of the grid, point-mass payload and a
rigid body (eq. (2.76)), feeds the payload estimate (the plant's payload
position with the sim's measurement noise of sec. 3.4.3) and the quadrotor's
velocity to :class:`companion.estimation.swing_frequency.SwingFrequencyEstimator`
at the controller rate, and reports the error of the estimate two swing
periods after the disturbance against the true frequency (eq. (3.20) for a
point mass, the lower root of eq. (2.73) for the rigid body). Writes
``swing_frequency.md`` and ``swing_frequency.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.estimation.swing_frequency import SwingFrequencyEstimator
from companion.frames import quat_to_rotation
from companion.pendulum import rigid_body_modes

LENGTHS_M = (0.3, 0.6, 1.0, 2.0, 3.0)
MASSES_KG = (0.2, 0.4, 0.8, 1.5)
#: rigid-body case: attachment 0.15 m above the payload's centre of mass, square section (eqs. 2.74-2.76)
RIGID_L2_M = 0.15


@dataclass(frozen=True)
class Case:
    cable_length_m: float
    payload_mass_kg: float
    rigid: bool
    controller: str = "A"


def _vehicle_file(case: Case, directory: Path) -> Path:
    """A copy of the Table 3.1 vehicle file with this case's cable, payload mass and body."""
    import tomlkit

    from companion.config import data_path

    doc = tomlkit.parse(data_path("pelican.toml").read_text())
    doc["payload"]["mass_kg"] = case.payload_mass_kg
    cable = doc["cable"][0]
    cable["unstretched_length_m"] = case.cable_length_m
    if case.rigid:
        ip = 2.0 / 3.0 * case.payload_mass_kg * RIGID_L2_M ** 2           # square section, sec. 2.4
        doc["payload"]["inertia_kg_m2"] = [ip, ip, ip]
        cable["payload_attachment_m"] = [0.0, 0.0, -RIGID_L2_M]
    name = f"veh_{case.cable_length_m:g}_{case.payload_mass_kg:g}_{'rigid' if case.rigid else 'point'}.toml"
    path = directory / name
    path.write_text(tomlkit.dumps(doc))
    return path


def run_case(case: Case, directory: Path, kick_m_s: float = 1.5, seed: int = 1) -> dict:
    """Fly the case, run the estimator on its payload estimate, return the errors (fractions)."""
    from companion.params import VehicleParams
    from sim_bridge.sim.scenario import Scenario, simulate
    from sim_bridge.plant.payload_noise import PayloadMeasurementNoise

    vfile = _vehicle_file(case, directory)
    vehicle = VehicleParams.from_toml(vfile)
    f_true = true_frequency_hz(case, vehicle)
    period = 1.0 / f_true
    sc = Scenario.load("sim1").replace(vehicle_file=str(vfile), duration_s=1.0 + 3.0 * period,
                                       payload_relative_velocity_m_s=(kick_m_s, 0.0, 0.0))
    sc = sc.with_vehicle(gravity_m_s2=9.8)
    run = simulate(sc, case.controller, noise=False)
    hist = run.history
    noise = PayloadMeasurementNoise(seed, sample_rate_hz=sc.controller_rate_hz)
    t = hist["t_s"]
    step = max(1, int(round(1.0 / (sc.controller_rate_hz * (t[1] - t[0])))))
    # the estimator starts from a 30 % wrong prior (as a wrongly configured cable would give)
    est = SwingFrequencyEstimator(1.3 * period, g=vehicle.gravity_m_s2)
    at_two = None
    mount = np.asarray(vehicle.cables[0].quad_attachment_m, dtype=float)   # r_Q^{q1}, FRD
    for k in range(0, t.size, step):
        quad = np.array([hist["quad_x_m"][k], hist["quad_y_m"][k], hist["quad_z_m"][k]])
        pay = np.array([hist["payload_x_m"][k], hist["payload_y_m"][k], hist["payload_z_m"][k]])
        vel = np.array([hist["quad_vx_m_s"][k], hist["quad_vy_m_s"][k], hist["quad_vz_m_s"][k]])
        rot = quat_to_rotation([hist[f"quad_q{c}"][k] for c in "wxyz"])
        rate = np.array([hist["quad_p_rad_s"][k], hist["quad_q_rad_s"][k], hist["quad_r_rad_s"][k]])
        pivot = quad + rot @ mount                                  # the cable's mount on the quadrotor
        pivot_vel = vel + rot @ np.cross(rate, mount)
        e = est.update(float(t[k]), pay + noise.noise(float(t[k]))[:3] - pivot, pivot_vel)
        if at_two is None and t[k] >= 2.0 * period:
            at_two = e
    final = est.estimate()
    at_two = at_two or final
    return {"cable_length_m": case.cable_length_m, "payload_mass_kg": case.payload_mass_kg,
            "body": "rigid" if case.rigid else "point", "controller": case.controller,
            "stable": bool(run.metrics.get("stable", False)),
            "true_frequency_hz": f_true,
            "error_after_two_periods": at_two.frequency_hz / f_true - 1.0,
            "confident_after_two_periods": at_two.confident, "relative_std_after_two_periods": at_two.relative_std, "excitation_periods": at_two.excitation_periods,
            "error_final": final.frequency_hz / f_true - 1.0}


def true_frequency_hz(case: Case, vehicle) -> float:
    """Small-amplitude swing frequency of the case's payload [Hz]: eq. (3.20) or eq. (2.76)."""
    g = vehicle.gravity_m_s2
    cable = vehicle.cables[0]
    stretch = vehicle.payload_mass_kg * g / cable.stiffness_N_per_m
    if not case.rigid:
        return math.sqrt(g / (vehicle.pendulum_length_m + stretch)) / (2.0 * math.pi)
    inertia = float(vehicle.payload_inertia_kg_m2[0])
    modes = rigid_body_modes(cable.unstretched_length_m + stretch, RIGID_L2_M, vehicle.payload_mass_kg,
                             inertia, g)
    return min(modes) / (2.0 * math.pi)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.swing_frequency_table", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/swing-frequency", help="output folder (default %(default)s)")
    ap.add_argument("--quick", action="store_true", help="three lengths and two masses only")
    ap.add_argument("--controller", default="A", choices=("A", "B", "C"), help="controller flown (default A: holds position, leaves the swing alone)")
    args = ap.parse_args(argv)
    lengths = (0.3, 1.0, 3.0) if args.quick else LENGTHS_M
    masses = (0.2, 1.5) if args.quick else MASSES_KG
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [Case(l, m, rigid, args.controller) for rigid in (False, True) for l in lengths for m in masses]
        for i, case in enumerate(cases, 1):
            rows.append(run_case(case, Path(tmp)))
            r = rows[-1]
            print(f"[{i}/{len(cases)}] l0 {r['cable_length_m']:g} m, m_p {r['payload_mass_kg']:g} kg, {r['body']}: "
                  f"error after 2 periods {100 * r['error_after_two_periods']:+.2f} %", file=sys.stderr)
    (out / "swing_frequency.json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = ["| body | l0 [m] | m_p [kg] | true f [Hz] | flight | error after 2 periods | confident | final error |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['body']} | {r['cable_length_m']:g} | {r['payload_mass_kg']:g} | "
                     f"{r['true_frequency_hz']:.4f} | {'stable' if r['stable'] else 'UNSTABLE'} | {100 * r['error_after_two_periods']:+.2f} % | "
                     f"{'yes' if r['confident_after_two_periods'] else 'no'} | {100 * r['error_final']:+.2f} % |")
    (out / "swing_frequency.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    stable = [r for r in rows if r["stable"]]
    worst = max((abs(r["error_after_two_periods"]) for r in stable), default=math.inf)
    print(f"worst error after two periods over the {len(stable)} stable flights: {100 * worst:.2f} %", file=sys.stderr)
    return 0 if worst <= 0.02 else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
