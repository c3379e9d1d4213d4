"""Differential-flatness feedforward of Appendix A against finite differences of the flat attitude."""
import math

import numpy as np
import pytest

from companion.control.flatness import flat_feedforward
from companion.frames import vee

G = 9.8


def _traj(t):
    """Analytic 3-D reference with its derivatives up to snap, and a yaw history."""
    w = np.array([1.3, 0.9, 1.7])
    A = np.array([1.5, 2.0, 0.4])
    ph = np.array([0.2, 1.0, 0.5])
    d = [A * np.sin(w * t + ph) * 0 + A * np.sin(w * t + ph)]
    d.append(A * w * np.cos(w * t + ph))
    d.append(-A * w ** 2 * np.sin(w * t + ph))
    d.append(-A * w ** 3 * np.cos(w * t + ph))
    d.append(A * w ** 4 * np.sin(w * t + ph))
    yaw = 0.4 * math.sin(0.8 * t)
    return d, (yaw, 0.32 * math.cos(0.8 * t), -0.256 * math.sin(0.8 * t))


def _ff(t):
    d, y = _traj(t)
    return flat_feedforward(d[2], d[3], d[4], *y, g=G)


@pytest.mark.parametrize("t", [0.0, 0.7, 1.9, 3.3])
def test_rates_match_finite_differences(t):
    """Appendix A: omega^Qdf = (R^T Rdot)^vee and omegadot^Qdf = d/dt omega^Qdf of the flat attitude
    (A.2)-(A.12), including the yaw components (exact form of (A.29), (A.40))."""
    h = 1e-5
    R0, w0, wd0 = _ff(t)
    Rp, wp, _ = _ff(t + h)
    Rm, wm, _ = _ff(t - h)
    Rdot = (Rp - Rm) / (2 * h)
    w_fd = vee(R0.T @ Rdot)
    np.testing.assert_allclose(w0, w_fd, atol=2e-7)
    np.testing.assert_allclose(wd0, (wp - wm) / (2 * h), atol=2e-6)
    # (A.1): the flat thrust axis is along -(a - g)
    d, _ = _traj(t)
    t_vec = d[2] - np.array([0, 0, G])
    np.testing.assert_allclose(R0[:, 2], -t_vec / np.linalg.norm(t_vec), atol=1e-12)
    np.testing.assert_allclose(R0.T @ R0, np.eye(3), atol=1e-12)


def test_appendix_yaw_rate_formula_limit():
    """(A.29)/(A.40) r = psidot z_z, alpha_3 = psiddot z_z are exact for a level thrust axis; with
    roll and pitch both non-zero they miss the phidot sin(theta) term (checked above by differences)."""
    a = np.array([2.0, -1.0, 0.5])
    R, w, wd = flat_feedforward(a, np.zeros(3), np.zeros(3), 0.3, 0.5, 0.2, g=G)
    assert abs(w[2] - 0.5 * R[2, 2]) > 1e-3
    R, w, wd = flat_feedforward(np.zeros(3), np.zeros(3), np.zeros(3), 0.3, 0.5, 0.2, g=G)
    assert w[2] == pytest.approx(0.5, rel=1e-12) and wd[2] == pytest.approx(0.2, rel=1e-12)


def test_hover_is_level_and_still():
    """Appendix A at hover: identity attitude, zero rates."""
    R, w, wd = flat_feedforward(np.zeros(3), np.zeros(3), np.zeros(3), g=G)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(w, 0.0, atol=1e-15)
    np.testing.assert_allclose(wd, 0.0, atol=1e-15)
