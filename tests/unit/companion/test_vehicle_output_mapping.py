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


# ------------------------------------------------------------- conventions on the wire: both sides of each bound
def test_wire_constants_are_the_documented_ones():
    """Module docstring, section 2: group_mlx = 0, controls[0..3] are the four motors."""
    assert om.ACTUATOR_GROUP == 0 and om.MOTOR_CHANNELS == 4
    assert om.DEFAULT_PX4_MIXER == "quad_w"
    assert np.array_equal(om.px4_mix(), om.px4_mix("quad_w"))


def test_normalized_thrust_is_affine_clipped_and_scalar_in_scalar_out():
    """F = F_min + thrust (F_max - F_min), thrust clipped to [0, 1] on both sides; a float gives a float."""
    lo, hi = om.collective_thrust_range_N(V)
    assert om.normalized_to_thrust_N(0.5, V) == pytest.approx(0.5 * (lo + hi), rel=1e-12)
    assert om.normalized_to_thrust_N(0.25, V) == pytest.approx(lo + 0.25 * (hi - lo), rel=1e-12)
    assert om.normalized_to_thrust_N(1.5, V) == pytest.approx(hi) and om.normalized_to_thrust_N(-0.5, V) == pytest.approx(lo)
    assert type(om.normalized_to_thrust_N(0.3, V)) is float
    f = om.normalized_to_thrust_N([0.0, 1.0], V)
    assert isinstance(f, np.ndarray) and f.shape == (2,)
    for bad in (float("inf"), [0.5, float("nan")]):
        with pytest.raises(ValueError, match="finite"):
            om.normalized_to_thrust_N(bad, V)
    assert om.thrust_N_to_normalized(0.5 * (lo + hi), V) == pytest.approx(0.5)


def test_pwm_and_control_follow_px4s_output_scaling():
    """PWM = PWM_min + (u + 1) / 2 (PWM_max - PWM_min): -1, 0, 1 <-> 1000, 1500, 2000 us, clipped to [-1, 1]."""
    for u, p in ((-1.0, 1000.0), (-0.5, 1250.0), (0.0, 1500.0), (0.5, 1750.0), (1.0, 2000.0)):
        assert om.control_to_pwm_us(u, V) == pytest.approx(p, abs=1e-9)
        assert om.pwm_us_to_control(p, V) == pytest.approx(u, abs=1e-12)
    assert om.control_to_pwm_us(1.5, V) == 2000.0 and om.control_to_pwm_us(-3.0, V) == 1000.0
    assert om.pwm_us_to_control(2200.0, V) == 1.0 and om.pwm_us_to_control(800.0, V) == -1.0
    narrow = V.replace(pwm_min_us=1100.0, pwm_max_us=1900.0)                # a vehicle's own PWM range
    assert om.control_to_pwm_us(0.5, narrow) == pytest.approx(1700.0)
    assert om.pwm_us_to_control(1100.0, narrow) == pytest.approx(-1.0)
    assert om.pwm_us_to_control(1300.0, narrow) == pytest.approx(-0.5)
    for fn in (om.control_to_pwm_us, om.pwm_us_to_control, om.pwm_us_to_rpm, om.rpm_to_pwm_us):
        assert type(fn(1500.0 if fn is not om.control_to_pwm_us else 0.2, V)) is float
    assert om.pwm_us_to_control(np.array([1000.0, 2000.0]), V).shape == (2,)
    assert om.control_to_pwm_us(np.array([-1.0, 1.0]), V).shape == (2,)


def test_pwm_to_rpm_clips_to_the_rotor_speed_range_on_both_sides():
    """Below idle: Omega_min; above the curve's top (or Omega_max's pulse): Omega_max (Table 3.1)."""
    assert om.pwm_us_to_rpm(900.0, V) == V.rpm_min
    assert om.pwm_us_to_rpm(1000.0, V) == V.rpm_min                        # below the 1056 us of idle
    assert om.pwm_us_to_rpm(2100.0, V) == V.rpm_max
    assert om.pwm_us_to_rpm(1e6, V) == V.rpm_max                           # beyond the vertex too
    w = om.pwm_us_to_rpm(np.array([1200.0, 1500.0, 1800.0]), V)
    assert np.all(np.diff(w) > 0) and np.all((V.rpm_min < w) & (w < V.rpm_max))


def test_pwm_beyond_the_curves_top_gives_the_speed_at_the_top():
    """An ESC curve whose vertex (-b / 2a) lies inside the speed range: a pulse above its maximum gives
    the vertex speed, not NaN; a linear curve (a = 0) is inverted as a line."""
    peaked = V.replace(pwm_coefficients=(-1e-4, 1.0, -1000.0))             # top: 1500 us at 5000 RPM
    assert om.pwm_us_to_rpm(1500.0, peaked) == pytest.approx(5000.0, rel=1e-6)
    assert om.pwm_us_to_rpm(1800.0, peaked) == pytest.approx(5000.0)
    assert om.pwm_us_to_rpm(1275.0, peaked) == pytest.approx(3500.0)        # -1e-4 3500^2 + 3500 - 1000
    linear = V.replace(pwm_coefficients=(0.0, 0.125, 500.0))
    assert om.pwm_us_to_rpm(1000.0, linear) == pytest.approx(4000.0)
    assert om.pwm_us_to_rpm(2000.0, linear) == V.rpm_max


def test_motor_commands_keep_the_motor_order_and_range():
    """controls[i] rises with motor i's speed only; speeds outside [Omega_min, Omega_max] are clipped first;
    a control exactly at -1 or 1 is in PX4's range, one beyond it or on channels 4..7 is refused."""
    rpm = [1000.0, 3000.0, 5000.0, 7000.0]
    c = om.rpm_to_actuator_controls(rpm, V)
    assert np.all(np.diff(c[:4]) > 0) and c[4:] == [0.0] * 4
    assert np.allclose(om.actuator_controls_to_rpm(c, V), rpm, atol=1e-6)
    assert om.rpm_to_actuator_controls([0.0, 9000.0, 840.0, 7800.0], V)[:4] == \
        om.rpm_to_actuator_controls([840.0, 7800.0, 840.0, 7800.0], V)[:4]
    assert np.allclose(om.actuator_controls_to_rpm([1.0, -1.0, 1.0, -1.0, 0, 0, 0, 0], V),
                       [om.pwm_us_to_rpm(2000.0, V), V.rpm_min] * 2)
    w = om.actuator_controls_to_rpm([-0.5, 0.0, 0.5, 0.9, 0, 0, 0, 0], V)
    assert w.shape == (4,) and np.all(np.diff(w) > 0)
    for i in range(4, 8):
        bad = [0.0] * 8
        bad[i] = -0.1
        with pytest.raises(ValueError, match=r"controls\[4..7\]"):
            om.actuator_controls_to_rpm(bad, V)
    for bad in ([0.0] * 7, [0.0] * 9, [0.0] * 4):
        with pytest.raises(ValueError, match="8 finite"):
            om.actuator_controls_to_rpm(bad, V)
    for bad in ([5000.0] * 5, [5000.0, float("inf"), 5000.0, 5000.0]):
        with pytest.raises(ValueError, match="4 finite"):
            om.rpm_to_actuator_controls(bad, V)


# ------------------------------------------------------------- PX4 mixer input: bounds and thrust model
@pytest.mark.parametrize("name", ["quad_w", "quad_x"])
def test_mixer_input_of_idle_and_full_motors(name):
    """All motors at 0: every input 0; all at 1: thrust 1, no torque; outputs beyond [0, 1] are taken at
    the bound (PX4's outputs cannot go further)."""
    mix = om.px4_mix(name)
    assert om.motor_outputs_to_mixer_controls([0.0] * 4, mix) == [0.0] * 8
    full = om.motor_outputs_to_mixer_controls([1.0] * 4, mix)
    assert np.allclose(full[:3], 0.0, atol=1e-12) and full[3] == pytest.approx(1.0) and full[4:] == [0.0] * 4
    assert om.motor_outputs_to_mixer_controls([1.5] * 4, mix) == full
    assert om.motor_outputs_to_mixer_controls([-0.5] * 4, mix) == [0.0] * 8
    x = [0.2, 0.9, 0.4, 0.6]
    assert om.motor_outputs_to_mixer_controls([0.2, 1.3, 0.4, 0.6], mix) == om.motor_outputs_to_mixer_controls(
        [0.2, 1.0, 0.4, 0.6], mix)
    assert om.motor_outputs_to_mixer_controls(x, mix)[3] == pytest.approx(np.mean(x))   # t_i = 1, torques sum to 0
    with pytest.raises(ValueError, match="4 finite"):
        om.motor_outputs_to_mixer_controls([0.5] * 3, mix)
    with pytest.raises(ValueError, match="4 finite"):
        om.motor_outputs_to_mixer_controls([0.5, 0.5, float("nan"), 0.5], mix)


def test_mixer_torque_inputs_are_clipped_to_px4s_range_on_both_sides():
    """quad_w asks roll +-1.009 of two diagonal motors at full and the other two at idle (motors 1, 2 are
    right of the x axis: roll +); PX4 clips its inputs to [-1, 1]."""
    mix = om.px4_mix("quad_w")
    up = om.motor_outputs_to_mixer_controls([0.0, 1.0, 1.0, 0.0], mix)
    down = om.motor_outputs_to_mixer_controls([1.0, 0.0, 0.0, 1.0], mix)
    raw = np.linalg.solve(mix, [0.0, 1.0, 1.0, 0.0])
    assert abs(raw[0]) > 1.0
    assert raw[0] > 1.0 and up[0] == 1.0 and down[0] == -1.0
    assert all(-1.0 <= v <= 1.0 for v in up[:3] + down[:3])
    assert up[3] == pytest.approx(0.5) and down[3] == pytest.approx(0.5)


def test_thrust_model_is_px4s_and_inverts_at_both_ends():
    """m = (1 - k) x + k x^2 (THR_MDL_FAC k): equal motors at x give thrust m; the mixer's inverse recovers x,
    with the default k = 0 (v1.13 SITL: linear) too, and near idle, where m is small."""
    mix = om.px4_mix("quad_w")
    k = 0.3
    for x in (0.0, 0.02, 0.5, 1.0):
        c = om.motor_outputs_to_mixer_controls([x] * 4, mix, thr_mdl_fac=k)
        assert c[3] == pytest.approx((1 - k) * x + k * x * x, abs=1e-12)
    for outs in ([0.0, 0.01, 0.02, 0.04], [0.3, 0.7, 0.5, 0.45], [1.0, 0.98, 0.99, 0.97]):
        for fac in (0.0, 0.3):
            c = om.motor_outputs_to_mixer_controls(outs, mix, thr_mdl_fac=fac)
            assert np.allclose(om.mixer_controls_to_motor_outputs(c, mix, thr_mdl_fac=fac), outs, atol=1e-9)
        c = om.motor_outputs_to_mixer_controls(outs, mix)
        assert np.allclose(om.mixer_controls_to_motor_outputs(c, mix), outs, atol=1e-9)


def test_mixer_outputs_stay_in_0_1_even_when_the_input_saturates():
    """Without PX4's desaturation, a roll beyond what the thrust allows is cut at the outputs' bounds
    (0 and 1), never NaN, with or without a thrust model."""
    mix = om.px4_mix("quad_x")
    for fac in (0.0, 0.3):
        out = om.mixer_controls_to_motor_outputs([1.0, 0.0, 0.0, 0.05, 0, 0, 0, 0], mix, thr_mdl_fac=fac)
        assert np.all(np.isfinite(out)) and out.min() == 0.0 and 0.0 < out.max() <= 1.0
        out = om.mixer_controls_to_motor_outputs([-1.0, 0.0, 0.0, 1.0], mix, thr_mdl_fac=fac)
        assert out.max() == 1.0 and out.min() > 0.0


@pytest.mark.parametrize("name", ["quad_w", "quad_x"])
def test_mix_of_a_frame_turned_by_90_deg_swaps_roll_and_pitch(name):
    """Turning the rotor positions by +90 deg about z (x' = -y, y' = x, FRD) swaps the roll and pitch arms:
    the new roll column is minus the old pitch column, the new pitch column the old roll column, yaw and
    thrust unchanged. PX4 scales roll and pitch by the larger of the two (n_rp), so neither may be favoured."""
    positions, ccw = om.PX4_GEOMETRIES[name]
    old = om.px4_normalized_mix(positions, ccw)
    turned = [(-y, x, z) for x, y, z in positions]
    new = om.px4_normalized_mix(turned, ccw)
    assert np.allclose(new[:, 0], -old[:, 1], atol=1e-9) and np.allclose(new[:, 1], old[:, 0], atol=1e-9)
    assert np.allclose(new[:, 2:], old[:, 2:], atol=1e-9)
    assert np.isclose(np.abs(new[:, :2]).max(), np.abs(old[:, :2]).max())
