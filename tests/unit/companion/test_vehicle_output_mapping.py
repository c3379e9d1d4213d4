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


# ------------------------------------------------------------- PX4 v1.13 mixer input (--output actuator)
#: PX4's rotor tables (roll, pitch, yaw, thrust scale per motor): quad_x as in MultirotorMixer.cpp's
#: test geometry, quad_w as found (float32) in the PX4 v1.13.3 SITL binary
PX4_QUAD_X = [[-0.707107, 0.707107, 1.0, 1.0], [0.707107, -0.707107, 1.0, 1.0],
              [0.707107, 0.707107, -1.0, 1.0], [-0.707107, -0.707107, -1.0, 1.0]]
PX4_QUAD_W = [[-0.495383, 0.707107, 0.765306, 1.0], [0.495383, -0.707107, 1.0, 1.0],
              [0.495383, 0.707107, -0.765306, 1.0], [-0.495383, -0.707107, -1.0, 1.0]]


def test_px4_normalized_mix_from_geometry_is_px4s_table():
    """px_generate_mixers.py --normalize's equations applied to PX4's geometry files give PX4's tables."""
    assert np.allclose(om.px4_mix("quad_x"), PX4_QUAD_X, atol=1e-6)
    assert np.allclose(om.px4_mix("quad_w"), PX4_QUAD_W, atol=1e-6)
    with pytest.raises(ValueError, match="unknown PX4 mixer"):
        om.px4_mix("hexa_x")


def test_quad_w_table_is_in_the_px4_1_13_binary():
    """The same numbers are in the real PX4 v1.13.3 binary (when its tree is unpacked here)."""
    import os
    import struct
    from pathlib import Path
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    exe = base / "px4-sitl-v1133" / "bin" / "px4"
    if not exe.exists():
        pytest.skip(f"no unpacked PX4 v1.13.3 at {exe}")
    data = exe.read_bytes()
    table = om.px4_mix("quad_w").astype("<f4")
    assert data.find(table.tobytes()) >= 0 or data.find(struct.pack("<16f", *np.round(table, 6).ravel())) >= 0


def _px4_mix_airmode_disabled(mix, c):
    """PX4 v1.13's MultirotorMixer::mix with MC_AIRMODE 0 and THR_MDL_FAC 0 (read from its source:
    roll/pitch/thrust mixed, thrust reduced only, roll then pitch desaturated, yaw added and
    desaturated up to 1.15, thrust reduced only), outputs in [0, 1] before PX4's 2 u - 1."""
    r, p, y, t = (np.asarray(mix)[:, k] for k in range(4))
    roll, pitch, yaw = (float(np.clip(v, -1, 1)) for v in c[:3])
    thrust = float(np.clip(c[3], 0, 1))

    def gain(vec, out, lo, hi):
        kmin = kmax = 0.0
        for v, o in zip(vec, out):
            if abs(v) < 1e-7:
                continue
            for bound, bad in ((lo, o < lo), (hi, o > hi)):
                if bad:
                    k = (bound - o) / v
                    kmin, kmax = min(kmin, k), max(kmax, k)
        return kmin + kmax

    def minimize(vec, out, lo=0.0, hi=1.0, reduce_only=False):
        k1 = gain(vec, out, lo, hi)
        if reduce_only and k1 > 0:
            return out
        out = out + k1 * vec
        return out + 0.5 * gain(vec, out, lo, hi) * vec

    out = roll * r + pitch * p + thrust * t
    out = minimize(t, out, reduce_only=True)
    out = minimize(r, out)
    out = minimize(p, out)
    out = out + yaw * y
    out = minimize(y, out, 0.0, 1.15)
    return minimize(t, out, reduce_only=True)


@pytest.mark.parametrize("name", ["quad_w", "quad_x"])
def test_mixer_input_makes_px4s_mixer_drive_each_motor_as_controller_c_asked(name):
    """c = M^-1 m: PX4's own mixing algorithm (airmode off, as v1.13 SITL) turns the companion's group 0
    back into the motor outputs Controller C asked for, for seeded motor speeds around hover; the
    plain inverse holds with a thrust model (THR_MDL_FAC 0.3) too."""
    rng = np.random.default_rng(31)
    mix = om.px4_mix(name)
    for _ in range(200):
        rpm = rng.uniform(4200.0, 5800.0, 4)
        c = om.rpm_to_mixer_controls(rpm, V, mix)
        assert c[4:] == [0.0] * 4 and all(-1 <= v <= 1 for v in c[:3]) and 0 <= c[3] <= 1
        x = (np.asarray(om.rpm_to_actuator_controls(rpm, V)[:4]) + 1.0) / 2.0
        assert np.allclose(_px4_mix_airmode_disabled(mix, c), x, atol=1e-9)
        pwm = 1000.0 + 1000.0 * _px4_mix_airmode_disabled(mix, c)
        assert np.allclose(om.pwm_us_to_rpm(pwm, V), rpm, rtol=1e-9)
        x2 = rng.uniform(0.0, 1.0, 4)
        c2 = om.motor_outputs_to_mixer_controls(x2, mix, thr_mdl_fac=0.3)
        assert np.allclose(om.mixer_controls_to_motor_outputs(c2, mix, thr_mdl_fac=0.3), x2, atol=1e-9)


def test_mixer_input_of_equal_motors_is_pure_thrust():
    """Four equal motors: no roll, pitch or yaw; thrust = the common output (t_i = 1)."""
    hover = np.full(4, 5100.0)
    c = om.rpm_to_mixer_controls(hover, V, om.px4_mix("quad_w"))
    x = (om.rpm_to_actuator_controls(hover, V)[0] + 1.0) / 2.0
    assert np.allclose(c[:3], 0.0, atol=1e-12) and c[3] == pytest.approx(x, abs=1e-12)
