"""Frame conventions of companion/frames.py: eqs. (3.1)-(3.4), (3.19), (4.9)."""
import numpy as np
import pytest

from companion import frames as F


def test_quaternion_rotation_is_body_to_ned_and_orthonormal():
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = F.quat_normalize(rng.normal(size=4))
        r = F.quat_to_rotation(q)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(F.rotation_to_quat(r), q, atol=1e-12)
    # yaw by +90 deg maps body x (forward) onto NED y (east)
    q = F.quat_from_axis_angle([0, 0, 1], np.pi / 2)
    assert np.allclose(F.quat_to_rotation(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_product_composes_rotations_eq_3_19():
    rng = np.random.default_rng(2)
    a, b = F.quat_normalize(rng.normal(size=4)), F.quat_normalize(rng.normal(size=4))
    assert np.allclose(F.quat_to_rotation(F.quat_multiply(a, b)),
                       F.quat_to_rotation(a) @ F.quat_to_rotation(b), atol=1e-12)


def test_skew_vee_and_euler_round_trip():
    a, b = np.array([0.3, -1.2, 2.0]), np.array([1.0, 0.5, -0.7])
    assert np.allclose(F.skew(a) @ b, np.cross(a, b))
    assert np.allclose(F.vee(F.skew(a)), a)
    r = F.euler_to_rotation(0.2, -0.3, 1.1)
    assert np.allclose(F.rotation_to_euler(r), [0.2, -0.3, 1.1])
    assert F.angle_from_down_deg([0, 0, 1]) == pytest.approx(0.0)
    assert F.angle_from_down_deg([1, 0, 1]) == pytest.approx(45.0)
    assert np.allclose(F.enu_to_ned(F.ned_to_enu([1.0, 2.0, 3.0])), [1, 2, 3])
