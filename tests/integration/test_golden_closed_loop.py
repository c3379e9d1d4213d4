"""Golden closed-loop metrics: absolute bounds on Controller C (Sims 1-3), D (Sims 5-6) and `hitl` (Sim 2, C).

The ordering tests (tests/integration/test_sims_ch4.py, tests/integration/test_hitl.py) compare controllers or compare hitl with
sim over shared code, so a control-law error present in both is invisible to them. These tests pin the
absolute values instead.

Where the numbers come from: measured at commit 8e0c3c5 (the same at 12fd2fa),
2026-12-15, with the built-in seeded scenarios (``sim_bridge/scenarios/simN.toml``; Sims 1-3
with their seeded measurement noise) by
``simulate(Scenario.from_toml(builtin_path(sim)), controller).metrics`` and, for hitl, by
``run_hitl(load_target("sim2")[0], controller="C", output=level)`` (lockstep). The thesis gives no numbers
for Sims 1-6 (figures only); its Tables 3.3/3.4 are checked in tests/integration/test_tables.py.

Tolerances, and why they catch a 5 % gain change (measured by perturbing each Table 3.2 gain and each MPC
weight group by x1.05, one at a time; docs/testing.md):

* ``simulate`` is deterministic (same numbers in every process), so lengths and angles are held to a
  relative 2e-4 and the time to +-3 deg (a multiple of the 5 ms record step) to 1 ms. The least
  sensitive gains, K_i^path and C_2, move some Sim 1-3 metric by 5e-4 to 9e-4 when scaled by 1.05;
  every other gain by 1e-3 to 6e-2.
* hitl is not bit-for-bit repeatable across processes (UDP delivery order within a lockstep step:
  measured spread up to 8e-4 relative on the residual swing, 4e-5 on the rest), so it gets 2e-3 on
  max/RMS XY error and max swing, 5e-3 on the residual swing, and one record step on the time. That
  catches k^path, K_p^path, K_d^path (4-6 %) and K_d^oscil, k^oscil, K_Omega^att (6e-3 to 1e-2) at every
  level; the smaller gains are left to the Sim 1-3 goldens above. What the hitl goldens add is the
  MAVLink path at each output level (setpoint scaling, quaternion sign, thrust normalisation), which
  ``simulate`` does not exercise.

If a change of physics or control is intended, re-measure (the snippet above) and update the table with
a line in the commit message saying why the numbers moved.
"""
from __future__ import annotations

import asyncio

import pytest

from sim_bridge.sim.scenario import Scenario, builtin_path, simulate

#: metric names, in the order of the tuples below
KEYS = ("max_xy_error_m", "rms_xy_error_m", "max_swing_deg", "residual_swing_deg", "time_to_damp_3deg_s")

#: (scenario, controller) -> golden metrics (KEYS order); measured as the module docstring says
SIM_GOLDEN = {
    ("sim1", "C"): (0.573249, 0.136966, 59.819143, 59.819143, 2.94),   # hold: residual = max (no maneuver)
    ("sim2", "C"): (0.114808, 0.056261, 19.598806, 0.579588, 6.225),
    ("sim3", "C"): (0.587907, 0.185577, 65.466631, 0.577216, 6.26),
    ("sim5", "D"): (0.073172, 0.044640, 23.352156, 0.536115, 6.465),
    ("sim6", "D"): (0.273790, 0.101488, 38.806024, 1.605086, 6.61),
}

#: output level -> golden metrics of `slungload hitl sim2 --controller C --output LEVEL` (KEYS order)
HITL_GOLDEN = {
    "setpoint": (0.149667, 0.073295, 19.522665, 0.718555, 6.22),
    "attitude": (0.114818, 0.054367, 19.833934, 0.655770, 6.25),
    "actuator": (0.117339, 0.055880, 19.849141, 0.663372, 6.25),
}

SIM_REL = 2e-4
SIM_TIME_ABS_S = 1e-3
HITL_REL = {"max_xy_error_m": 2e-3, "rms_xy_error_m": 2e-3, "max_swing_deg": 2e-3, "residual_swing_deg": 5e-3}
HITL_TIME_ABS_S = 0.0051


def deviations(metrics: dict, golden: tuple, rel: dict, time_abs_s: float) -> list[str]:
    """The metrics outside their tolerance, as readable strings (empty: all within)."""
    bad = []
    for key, want in zip(KEYS, golden):
        got = metrics[key]
        if got is None:
            bad.append(f"{key}: None, golden {want}")
        elif key == "time_to_damp_3deg_s":
            if abs(got - want) > time_abs_s:
                bad.append(f"{key}: {got:.4f} s, golden {want} s (+-{time_abs_s} s)")
        elif abs(got - want) > rel[key] * abs(want):
            bad.append(f"{key}: {got:.6f}, golden {want} ({(got - want) / want:+.2e} rel, tol {rel[key]:.0e})")
    return bad


@pytest.mark.parametrize("sim,controller", list(SIM_GOLDEN))
def test_sim_metrics_match_golden(sim, controller):
    """Sims 1-3 with C (thesis sec. 3.4.3) and Sims 5-6 with D (sec. 4.3): absolute metrics pinned."""
    res = simulate(Scenario.from_toml(builtin_path(sim)), controller)
    assert res.error is None and res.metrics["stable"], res.error
    bad = deviations(res.metrics, SIM_GOLDEN[sim, controller], dict.fromkeys(KEYS, SIM_REL), SIM_TIME_ABS_S)
    assert not bad, f"{sim}/{controller}: " + "; ".join(bad)


@pytest.mark.parametrize("output", list(HITL_GOLDEN))
def test_hitl_sim2_metrics_match_golden(output):
    """`hitl` Sim 2 with Controller C at each output level (lockstep): absolute metrics pinned."""
    from sim_bridge.hitl.command import load_target, run_hitl

    sc, is_sched = load_target("sim2")
    result, m = asyncio.run(run_hitl(sc, controller="C", output=output, status=False, plots=False,
                                     is_schedule=is_sched))
    assert result.exit_code == 0 and m["stable"], result.reason
    assert m["nonfinite_commands"] == 0 and m["vehicle_setpoints_rejected"] == 0
    bad = deviations(m, HITL_GOLDEN[output], HITL_REL, HITL_TIME_ABS_S)
    assert not bad, f"hitl sim2/C/{output}: " + "; ".join(bad)
