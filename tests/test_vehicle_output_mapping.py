"""companion/mavlink/output_mapping.py: the shared thrust and actuator conventions.

Checks the thrust range of eqs. (5.11)/(3.48) (four motors between Omega_min
and Omega_max), that the ESC curve eq. (5.13) (sign-corrected) maps PWM 2000 us
to Omega_max = 7800 RPM as the thesis states, and that the companion's encoding
and the vehicle's decoding are exact inverses.
"""
import numpy as np
import pytest

from companion.mavlink import output_mapping as om
from companion.params import VehicleParams

V = VehicleParams.from_toml()


def test_thrust_mapping_spans_motor_range_and_round_trips():
    """thrust 0 -> 4 k_t Omega_min^2, 1 -> 4 k_t Omega_max^2 (eq. 5.11); N -> normalised -> N is identity."""
    lo, hi = om.collective_thrust_range_N(V)
    assert lo == pytest.approx(4 * V.k_t_N_per_rpm2 * V.rpm_min ** 2, rel=1e-12)
    assert hi == pytest.approx(4 * V.k_t_N_per_rpm2 * V.rpm_max ** 2, rel=1e-12)
    assert om.normalized_to_thrust_N(0.0, V) == pytest.approx(lo)
    assert om.normalized_to_thrust_N(1.0, V) == pytest.approx(hi)
    f = np.linspace(lo, hi, 17)
    assert np.allclose(om.normalized_to_thrust_N(om.thrust_N_to_normalized(f, V), V), f, atol=1e-9)
    hover = om.hover_thrust_normalized(V)
    assert om.normalized_to_thrust_N(hover, V) == pytest.approx(V.total_mass_kg * V.gravity_m_s2)
    assert om.thrust_N_to_normalized(1e6, V) == 1.0 and om.thrust_N_to_normalized(-5, V) == 0.0
    with pytest.raises(ValueError):
        om.normalized_to_thrust_N(float("nan"), V)


def test_esc_curve_gives_thesis_maximum_speed():
    """Eq. (5.13) with a = -1.661e-6: PWM 2000 us <-> ~7800 RPM (thesis sec. 5.4.2)."""
    assert om.pwm_us_to_rpm(2000.0, V) == pytest.approx(7800.0, abs=10.0)
    w = np.linspace(V.rpm_min, V.rpm_max, 50)
    assert np.allclose(om.pwm_us_to_rpm(om.rpm_to_pwm_us(w, V), V), w, atol=1e-6)


def test_actuator_controls_round_trip_and_validation():
    """Companion encoding (rpm -> controls) and vehicle decoding (controls -> rpm) are inverse on [Omega_min, Omega_max]."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        rpm = rng.uniform(V.rpm_min, V.rpm_max, 4)
        c = om.rpm_to_actuator_controls(rpm, V)
        assert len(c) == 8 and all(-1 <= x <= 1 for x in c) and c[4:] == [0.0] * 4
        assert np.allclose(om.actuator_controls_to_rpm(c, V), rpm, atol=1e-6)
    # -1 (PWM 1000 us) is below the idle speed: clipped to Omega_min
    assert np.allclose(om.actuator_controls_to_rpm([-1] * 4 + [0] * 4, V), V.rpm_min)
    with pytest.raises(ValueError):
        om.actuator_controls_to_rpm([float("nan")] + [0] * 7, V)
    with pytest.raises(ValueError):
        om.actuator_controls_to_rpm([0] * 4 + [0.5] + [0] * 3, V)
    for bad in (1.5, -1.0001, 1e9):          # outside PX4's [-1, 1]: refused, not clipped
        with pytest.raises(ValueError, match=r"\[-1, 1\]"):
            om.actuator_controls_to_rpm([0, bad, 0, 0] + [0] * 4, V)
    with pytest.raises(ValueError):
        om.rpm_to_actuator_controls([1000, 1000, 1000], V)
