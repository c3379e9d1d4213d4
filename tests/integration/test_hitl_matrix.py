"""Every controller A-E at every output level flies `slungload hitl` to the end (the controller contract of companion.control.interface).

Short flights (the first 1.2 s of thesis Sim 2, lockstep) so that the 15 combinations stay fast; the
point is the contract between the controller and the flight (every ControlOutput field the output level
sends exists and is finite), not the damping, which tests/integration/test_hitl.py checks on whole scenarios."""
from __future__ import annotations

import asyncio
import subprocess
import sys

import numpy as np
import pytest

from companion.control.factory import CONTROLLERS
from companion.mavlink.flight_config import OUTPUTS
from sim_bridge.hitl.command import load_target, run_hitl


@pytest.mark.parametrize("output", OUTPUTS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_controller_flies_every_output_level(controller, output):
    sc, _ = load_target("sim2")
    result, m = asyncio.run(run_hitl(sc.replace(duration_s=1.2), controller=controller, output=output,
                                     status=False, plots=False))
    assert result.exit_code == 0, result.reason
    assert m["nonfinite_commands"] == 0 and m["vehicle_setpoints_rejected"] == 0
    h = result.history
    assert h["t_s"][-1] >= 1.2 - 1e-6
    cols = [c for c in h if c.startswith(("quad_", "ref_")) and c != "ref_swing_angle_deg"]
    if output != "setpoint":
        cols += [c for c in h if c.startswith(("rpm_cmd_", "f_des_", "payload_ref_"))]
        cols += ["thrust_cmd_N", "thrust_normalized", "ref_swing_angle_deg", "held", "saturated"]
    for c in cols:
        assert np.all(np.isfinite(h[c])), c
    assert np.all(np.isfinite([v for v in m.values() if isinstance(v, float) and v == v]))


@pytest.mark.parametrize("controller", ["D", "E"])
def test_mpc_at_attitude_level_from_the_command_line(controller, run_dir):
    """`slungload hitl sim2 --controller D|E --output attitude` exits 0 (it stopped at the first flying
    tick when the MPC's output lacked the desired body rates)."""
    rc = subprocess.run([sys.executable, "-m", "companion.cli", "hitl", "sim2", "--controller", controller,
                         "--output", "attitude", "--out", str(run_dir), "--quiet", "--no-plots", "--no-compare"],
                        capture_output=True, text=True, timeout=600)
    assert rc.returncode == 0, rc.stderr[-2000:]
