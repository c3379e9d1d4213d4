"""Position stage, eqs. (3.34)-(3.38), against the equations written out by hand (survivors of the
mutation report, docs/testing.md: integral start, default f^oscil, sign of F^thrust)."""
import numpy as np
import pytest

from companion.control.gains import ControllerGains
from companion.control.position import PositionPID, thrust_magnitude

G = ControllerGains(pos_ki_N_per_m_s=(0.7, 0.8, 16.0), k_path=1.3, k_oscil=0.6)
M_KG, GRAV = 1.9, 9.8


def _want(dt, e_int, r, v, rd, vd, ad, fo):
    ep = np.subtract(rd, r)
    e_int = e_int + dt * ep
    fp = np.array(G.pos_kp_N_per_m) * ep + np.array(G.pos_kd_N_s_per_m) * np.subtract(vd, v) \
        + np.array(G.pos_ki_N_per_m_s) * e_int
    fd = G.k_path * fp + G.k_oscil * np.asarray(fo) + M_KG * (np.asarray(ad) - [0.0, 0.0, GRAV])
    return fd, fp, e_int


def test_fresh_and_reset_pid_follow_eqs_3_34_3_35_from_a_zero_integral():
    """(3.35) integral starts at zero, (3.34) f^des = k^path f^path + k^oscil f^oscil + m (a^dq - g e3)
    (NED), for a fresh controller, after reset(), and with the default f^oscil = 0."""
    rng = np.random.default_rng(3)
    pid = PositionPID(G, M_KG, GRAV)
    for trial in range(2):
        e_int = np.zeros(3)
        for _ in range(4):
            r, v, rd, vd, ad, fo = (rng.normal(size=3) for _ in range(6))
            fd, fp = pid.update(0.01, r, v, rd, vd, ad, fo)
            wfd, wfp, e_int = _want(0.01, e_int, r, v, rd, vd, ad, fo)
            np.testing.assert_allclose(fp, wfp, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(fd, wfd, rtol=1e-12, atol=1e-12)
        pid.reset()
    fd, _ = pid.update(0.01, r, v, rd, vd, ad)                       # default f^oscil
    wfd, _, _ = _want(0.01, np.zeros(3), r, v, rd, vd, ad, np.zeros(3))
    np.testing.assert_allclose(fd, wfd, rtol=1e-12, atol=1e-12)


def test_thrust_magnitude_eq_3_38_is_positive_at_hover():
    """F^thrust = f^des . (-R e3): hover (f^des = -m g e3, R = I) gives +m g; a tilt gives the projection."""
    assert thrust_magnitude([0.0, 0.0, -M_KG * GRAV], np.eye(3)) == pytest.approx(M_KG * GRAV, rel=1e-15)
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    f = np.array([1.0, 0.5, -20.0])
    assert thrust_magnitude(f, R) == pytest.approx(-(f @ R[:, 2]), rel=1e-15)
