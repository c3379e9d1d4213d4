"""Swing prediction of thesis sec. 3.3.1.1, eqs. (3.28)-(3.33)."""
import math

import numpy as np
import pytest

from companion.control.swing_prediction import SwingPredictor
from companion.shaping import make_shaper
from companion.trajectory import plan

L = 1.05
G = 9.8
TD = 2 * math.pi * math.sqrt(L / G)


def _run(pred, traj, t_end, dt, maneuvering=lambda t: True):
    out = []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        s = traj.sample(t)
        rdp, vdp = pred.update(t, s.position, s.velocity, s.acceleration, maneuvering(t))
        out.append((t, np.array(rdp) - s.position, np.array(vdp) - s.velocity))
    return out


def test_constant_acceleration_matches_analytic_pendulum():
    """(3.30) with x^dp(0) = x^dq(0), xdot^dp(0) = xdot^dq(0): for constant a, the offset is
    e(t) = -(a / w^2)(1 - cos w t) (exact discretisation at 100 Hz)."""
    pred = SwingPredictor(L, TD)
    w = 2 * math.pi / TD
    a = 0.7
    for k in range(301):
        t = 0.01 * k
        p = np.array([0.5 * a * t * t, 0.0, 0.0])
        rdp, vdp = pred.update(t, p, [a * t, 0, 0], [a, 0, 0])
        e = rdp[0] - p[0]
        assert e == pytest.approx(-(a / w ** 2) * (1 - math.cos(w * t)), abs=1e-12)
        assert vdp[0] - a * t == pytest.approx(-(a / w) * math.sin(w * t), abs=1e-12)


def test_constraints_hold():
    """(3.31) |r^dp - r^dq| = l with the payload below (NED +z); (3.32) relative velocity is
    perpendicular to the predicted cable."""
    sh = make_shaper("2ei", TD)
    traj = plan({"position": [0, 0, 0], "velocity": [6, 0, 0]},
                {"position": [3, 7, 0], "velocity": [-3, 0, 0]}, 7.0, sh)
    pred = SwingPredictor(L, TD)
    for t, e, ed in _run(pred, traj, 7.0, 0.01):
        assert np.linalg.norm(e) == pytest.approx(L, rel=1e-12)
        assert e[2] > 0
        assert abs(e @ ed) < 1e-12


@pytest.mark.parametrize("kind", ["2ei", "zv"])
def test_shaped_maneuver_leaves_no_residual_swing(kind):
    """Sec. 3.3.1.1: driven by a trajectory shaped for the model's own frequency (PRV 0), the
    second-order prediction ends the maneuver at rest under the quadrotor (zero residual)."""
    sh = make_shaper(kind, TD)
    traj = plan({"position": [0, 0, 0], "velocity": [6, 0, 0]},
                {"position": [3, 7, 0], "velocity": [-3, 0, 0]}, 7.0, sh)
    pred = SwingPredictor(L, TD)
    hist = _run(pred, traj, 10.0, 0.01)
    peak = max(math.degrees(math.asin(math.hypot(e[0], e[1]) / L)) for _, e, _ in hist)
    resid = max(math.degrees(math.asin(math.hypot(e[0], e[1]) / L)) for t, e, _ in hist if t >= 7.0)
    assert peak > 5.0                      # the maneuver does swing the reference
    assert resid < 0.02                    # and none is left once it ends


def test_at_rest_reference_and_restart():
    """(3.33) when not maneuvering: payload l below the reference, same velocity; a new
    maneuver restarts the model from rest."""
    pred = SwingPredictor(L, TD)
    rdp, vdp = pred.update(0.0, [1, 2, -3], [0.5, 0, 0], [0.3, 0.1, 0], maneuvering=False)
    assert rdp == (1.0, 2.0, -3.0 + L) and vdp == (0.5, 0.0, 0.0)
    assert pred.swing_angle_deg == 0.0
    pred.update(0.0, [0, 0, 0], [0, 0, 0], [1.0, 0, 0])
    pred.update(0.5, [0, 0, 0], [0, 0, 0], [1.0, 0, 0])
    assert pred.swing_angle_deg > 1.0
    pred.update(0.6, [0, 0, 0], [0, 0, 0], [0, 0, 0], maneuvering=False)
    rdp, _ = pred.update(0.7, [0, 0, 0], [0, 0, 0], [1.0, 0, 0])
    assert rdp[0] == 0.0                   # restarted: e = 0 at the first sample
