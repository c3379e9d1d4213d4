"""Slung-load natural frequency: thesis sec. 2.4, eqs. (2.55)-(2.76), and eq. (3.20)."""
import math

import numpy as np
import pytest
from scipy.linalg import eigh

from companion.pendulum import (pendulum_length, point_mass_frequency, point_mass_period,
                                rigid_body_matrices, rigid_body_modes, square_section_inertia)


def test_point_mass_thesis_values():
    """Sec. 2.3.3: l = 0.5 m gives omega = 4.427 rad/s and T_d = 1.4192 s (g = 9.8, eqs. (2.55)-(2.56))."""
    assert point_mass_frequency(0.5, g=9.8) == pytest.approx(4.427, abs=5e-4)
    assert point_mass_period(0.5, g=9.8) == pytest.approx(1.4192, abs=5e-5)
    assert point_mass_period(2.0, 9.81) * point_mass_frequency(2.0, 9.81) == pytest.approx(2 * math.pi)


def test_pendulum_length_eq_3_20():
    """Eq. (3.20): l = l_1^0 + ||x^{p1}||, the cable plus the attachment-to-centre-of-mass distance."""
    assert pendulum_length(1.0, [0.0, 0.0, -0.05]) == pytest.approx(1.05)
    assert pendulum_length(1.0, [0.03, 0.0, 0.04]) == pytest.approx(1.05)
    assert pendulum_length(0.8, 0.1) == pytest.approx(0.9)
    with pytest.raises(ValueError, match="cable_unstretched_m"):
        pendulum_length(-1.0, [0, 0, 0])
    with pytest.raises(ValueError, match="payload_attachment_m"):
        pendulum_length(1.0, [0, 0])


@pytest.mark.parametrize("l1,l2,m,ip", [(1.0, 0.1, 0.3, None), (0.6, 0.3, 2.0, None),
                                        (2.0, 0.05, 1.0, 0.004), (0.5, 0.5, 0.7, 0.2),
                                        (1.3, 0.9, 5.0, 0.01)])
def test_rigid_body_modes_match_eigen_solve_of_eq_2_71(l1, l2, m, ip):
    """omega_1, omega_2 of eq. (2.73) (discriminant corrected) are the generalised eigenvalues of
    K v = w^2 M v for M, K of eq. (2.71); omega_1 > omega_2."""
    mm, kk = rigid_body_matrices(l1, l2, m, ip, g=9.81)
    w2 = np.sqrt(np.sort(eigh(kk, mm, eigvals_only=True)))
    w1_hat, w2_hat = rigid_body_modes(l1, l2, m, ip, g=9.81)
    assert w1_hat == pytest.approx(w2[1], rel=1e-10)
    assert w2_hat == pytest.approx(w2[0], rel=1e-10)
    assert w1_hat > w2_hat
    for w in (w1_hat, w2_hat):   # det(K - w^2 M) = 0, eq. (2.72)
        assert abs(np.linalg.det(kk - w * w * mm)) <= 1e-9 * np.linalg.norm(kk) * np.linalg.norm(mm)


def test_discriminant_typo_of_eq_2_73():
    """Eq. (2.73) prints 4 m^3 l1^3 l2^3 g^2 I_p; det(K - w^2 M) gives 4 m^3 g^2 l1^3 l2 I_p. The printed
    form does not solve eq. (2.72), the corrected one does and agrees with eq. (2.74)."""
    l1, l2, m, g = 0.9, 0.3, 1.5, 9.81
    ip = square_section_inertia(m, l2)
    b = m * m * g * l1 * l2 * (l1 + l2) + ip * m * g * l1
    a = m * l1 * l1 * ip
    printed = (b - math.sqrt(b * b - 4 * m ** 3 * l1 ** 3 * l2 ** 3 * g * g * ip)) / (2 * a)
    w1, w2 = rigid_body_modes(l1, l2, m, None, g)
    assert abs(printed - w2 ** 2) / w2 ** 2 > 1e-3
    # eq. (2.74) (square section) as printed:
    b74 = m * m * g * l1 * l2 * (l1 + l2) + 2 / 3 * m * m * g * l1 * l2 ** 2
    d74 = math.sqrt(b74 ** 2 - 8 / 3 * m ** 4 * l1 ** 3 * l2 ** 3 * g * g)
    den = 4 / 3 * m * m * l1 ** 2 * l2 ** 2
    assert w1 ** 2 == pytest.approx((b74 + d74) / den, rel=1e-12)
    assert w2 ** 2 == pytest.approx((b74 - d74) / den, rel=1e-12)
    # eqs. (2.75), (2.76): the mass cancels
    b75 = g * l1 * l2 * (l1 + l2) + 2 / 3 * g * l1 * l2 ** 2
    d75 = math.sqrt(b75 ** 2 - 8 / 3 * l1 ** 3 * l2 ** 3 * g * g)
    assert w2 ** 2 == pytest.approx((b75 - d75) / (4 / 3 * l1 ** 2 * l2 ** 2), rel=1e-12)
    assert rigid_body_modes(l1, l2, 7.0, None, g) == pytest.approx((w1, w2), rel=1e-12)


def test_potential_typo_of_eq_2_67():
    """Eq. (2.67) writes l_2 (1 - alpha_1^2/2); the expansion of l_2 cos(alpha_2) is l_2 (1 - alpha_2^2/2).
    The Hessians of V = -m g (l1 cos a1 + l2 cos a2) and of T (eq. (2.65)) at rest are K and M of
    eq. (2.71); the printed potential would instead give K = diag(m g (l1 + l2), 0)."""
    l1, l2, m, g = 1.1, 0.2, 0.8, 9.81
    mm, kk = rigid_body_matrices(l1, l2, m, 0.01, g)
    h = 1e-4

    def pot(a1, a2):
        return -m * g * (l1 * math.cos(a1) + l2 * math.cos(a2))

    hess = np.array([[(pot(h, 0) - 2 * pot(0, 0) + pot(-h, 0)) / h ** 2, 0.0],
                     [0.0, (pot(0, h) - 2 * pot(0, 0) + pot(0, -h)) / h ** 2]])
    assert np.allclose(hess, kk, rtol=1e-6)
    printed_hessian_22 = 0.0   # -m g l2 (1 - a1^2/2) has no alpha_2 dependence
    assert not math.isclose(printed_hessian_22, kk[1, 1])

    def kinetic(d1, d2):   # eq. (2.65) at alpha_1 = alpha_2 = 0
        return 0.5 * m * (l1 ** 2 * d1 ** 2 + l2 ** 2 * d2 ** 2 + 2 * l1 * l2 * d1 * d2) + 0.5 * 0.01 * d2 ** 2

    assert kinetic(1, 1) - kinetic(1, 0) - kinetic(0, 1) == pytest.approx(mm[0, 1], rel=1e-12)
    assert 2 * kinetic(1, 0) == pytest.approx(mm[0, 0]) and 2 * kinetic(0, 1) == pytest.approx(mm[1, 1])


def test_limits_l2_to_zero_and_point_mass_body():
    """Fig. 2.13: as l2 -> 0 the pendulous mode tends to the point-mass sqrt(g/l1) and the mount mode
    stiffens without bound; with I_p -> 0 the body is a point mass at l1 + l2: omega_2^2 -> g/(l1+l2)."""
    l1, g = 1.0, 9.8
    prev = None
    for l2 in (1e-2, 1e-3, 1e-4, 1e-6):
        w1, w2 = rigid_body_modes(l1, l2, 0.5, None, g)
        assert w2 == pytest.approx(math.sqrt(g / l1), rel=3 * l2)
        if prev is not None:
            assert w1 > prev
        prev = w1
    w1, w2 = rigid_body_modes(0.7, 0.3, 1.0, 1e-12, g)
    assert w2 ** 2 == pytest.approx(g / 1.0, rel=1e-9)
    # Fig. 2.13 (l = l1 + l2 = 1 m): small error for l2 << l1, significant as l2 ~ l1
    err = [abs(2 * math.pi / rigid_body_modes(1 - f, f, 1.0, None, g)[1] - point_mass_period(1.0, g))
           / point_mass_period(1.0, g) for f in (0.01, 0.1, 0.5)]
    assert err[0] < 0.01 and err[0] < err[1] < err[2]


def test_bad_input():
    """Non-positive lengths, masses or g raise ValueError naming the argument."""
    with pytest.raises(ValueError, match="length_m"):
        point_mass_period(0.0)
    with pytest.raises(ValueError, match="l2_m"):
        rigid_body_modes(1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="mass_kg"):
        rigid_body_modes(1.0, 0.1, float("nan"))
    with pytest.raises(ValueError, match="inertia_kg_m2"):
        rigid_body_modes(1.0, 0.1, 1.0, -1.0)


def test_point_mass_length_inverts_eq_2_56():
    """l = g (T_d / 2 pi)^2: the 0.5 m gantry cable of ch. 2 has T_d = 1.4192 s at g = 9.80."""
    from companion.pendulum import point_mass_length, point_mass_period

    assert point_mass_length(1.4192, 9.80) == pytest.approx(0.5, rel=1e-4)
    for length in (0.3, 1.0, 3.0):
        assert point_mass_length(point_mass_period(length, 9.81), 9.81) == pytest.approx(length, rel=1e-12)
