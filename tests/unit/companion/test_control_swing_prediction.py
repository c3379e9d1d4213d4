"""Swing prediction of thesis sec. 3.3.1.1, eqs. (3.28)-(3.33)."""
import math

import numpy as np
import pytest

from companion.control.swing_prediction import SwingPredictor
from companion.shaping import make_shaper
from companion.trajectory import plan
from scipy.integrate import solve_ivp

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


# --- Swing prediction, eqs. (3.28)-(3.33), against an accurate ODE solution for time-varying accelerations.
# Eq. (3.30) for the offset e = x^dp - x^dq is e'' = -(2 pi / T_d)^2 e - xddot^dq(t). The predictor integrates it
# at the controller rate with a first-order hold on the reference acceleration; a zero-order hold (or any other
# step error) lags by half a step and shows up at the millimetre level, far above the FOH's O(dt^2) error.
L_M = 1.05
T_D = 2.0 * math.pi * math.sqrt(L_M / 9.8)
W2 = (2.0 * math.pi / T_D) ** 2


def _reference_offsets(acc, t_end, times):
    """e(t), edot(t) of e'' = -w^2 e - acc(t), e(0) = edot(0) = 0, DOP853 at 1e-12."""
    sol = solve_ivp(lambda t, y: [y[1], -W2 * y[0] - acc(t)], (0.0, t_end), [0.0, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-14, t_eval=times, max_step=0.01)
    return sol.y[0], sol.y[1]


def _predict(acc, times):
    pred = SwingPredictor(L_M, T_D)
    out = []
    for t in times:
        a = acc(t)
        p, v = pred.update(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (a, 0.5 * a, 0.0), maneuvering=True)
        out.append((p[0], v[0], p[1], v[1]))
    return np.array(out)


@pytest.mark.parametrize("rate_hz", [100.0, 250.0])
def test_sinusoidal_acceleration(rate_hz):
    acc = lambda t: 2.0 * math.sin(1.5 * t)            # noqa: E731  [m/s^2], half the swing frequency
    times = np.arange(0.0, 6.0 + 1e-9, 1.0 / rate_hz)
    e, ed = _reference_offsets(acc, times[-1], times)
    got = _predict(acc, times)
    assert np.max(np.abs(got[:, 0] - e)) < 2e-4            # m (a ZOH is off by ~5e-3 m at 100 Hz)
    assert np.max(np.abs(got[:, 1] - ed)) < 5e-4           # m/s
    assert np.max(np.abs(got[:, 2] - 0.5 * e)) < 1e-4      # y axis, half the acceleration: linear


def test_shaped_quintic_acceleration_and_its_zero_residual():
    """A 2EI-shaped 8 m move: the predicted swing follows the exact ODE, and after the move the prediction
    is (nearly) at rest, the property the shaper was designed for (eq. (2.3) at the design frequency)."""
    traj = plan({"position": [0.0, 0.0, 0.0]}, {"position": [8.0, 0.0, 0.0]}, 7.0, make_shaper("2ei", T_D))
    acc = lambda t: float(traj.sample(min(t, 7.0)).acceleration[0]) if t <= 7.0 else 0.0   # noqa: E731
    times = np.arange(0.0, 10.0 + 1e-9, 0.01)
    e, ed = _reference_offsets(acc, times[-1], times)
    got = _predict(acc, times)
    assert np.max(np.abs(got[:, 0] - e)) < 2e-4
    after = times > 7.0
    amplitude = np.sqrt(got[after, 0] ** 2 + got[after, 1] ** 2 / W2)
    assert np.max(np.abs(e)) > 0.1 and np.max(amplitude) < 0.01 * np.max(np.abs(e)) + 1e-3


# ---- added for the mutation report (docs/testing.md)
@pytest.mark.parametrize("bad", [(0.0, 2.0), (1.0, 0.0), (-1.0, 2.0)])
def test_non_positive_length_or_period_is_refused(bad):
    with pytest.raises(ValueError):
        SwingPredictor(*bad)


def test_swing_angle_and_the_89_deg_clamp_of_eqs_3_31_3_32():
    """swing_angle_deg = asin(|e_xy| / l); an offset beyond 89 deg is scaled back to |e_xy|^2 = 0.9999 l^2
    keeping its direction, and (3.31)-(3.32) then hold on the clamped offset."""
    l = 1.5
    p = SwingPredictor(l, 2.0)
    p.active = True
    p.ex, p.ey, p.vx, p.vy = l * math.sin(math.radians(30.0)) * 0.6, l * math.sin(math.radians(30.0)) * 0.8, 0.4, -0.2
    assert p.swing_angle_deg == pytest.approx(30.0, abs=1e-12)
    (x, y, z), (vx, vy, vz) = p.payload_reference((1.0, 2.0, -3.0), (0.1, 0.2, 0.3))
    ex, ey, ez = x - 1.0, y - 2.0, z + 3.0
    assert math.hypot(ex, ey, ez) == pytest.approx(l, rel=1e-12)
    assert ex * 0.4 + ey * -0.2 + ez * (vz - 0.3) == pytest.approx(0.0, abs=1e-12)
    p.ex, p.ey = 3.0 * l, -4.0 * l                      # |e| = 5 l: beyond the cable
    (x, y, z), _ = p.payload_reference((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert math.hypot(x, y) == pytest.approx(l * math.sqrt(0.9999), rel=1e-12)
    assert (x / math.hypot(x, y), y / math.hypot(x, y)) == pytest.approx((0.6, -0.8), abs=1e-12)
    assert z == pytest.approx(l * 0.01, rel=1e-9)
