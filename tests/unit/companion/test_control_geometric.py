"""Controllers A, B, C (sec. 3.3, 3.4.2): contracts of the assembled geometric controller."""
import math

import numpy as np
from dataclasses import replace

from companion.control.interface import ControlOutput, Reference
import pytest

from companion.control.factory import make_controller
from companion.control.gains import ControllerGains
from companion.control.geometric import GeometricController
from companion.params import VehicleParams

VEH = VehicleParams.from_toml().replace(gravity_m_s2=9.8)
L = VEH.pendulum_length_m


def _meas(**kw):
    m = {"quad_position": np.zeros(3), "quad_velocity": np.zeros(3),
         "quad_quaternion": np.array([1.0, 0, 0, 0]), "quad_body_rate": np.zeros(3),
         "payload_position": np.array([0, 0, L]), "payload_velocity": np.zeros(3)}
    m.update(kw)
    return m


REF = Reference.hold(np.zeros(3))


@pytest.mark.parametrize("variant", ["A", "B", "C"])
def test_hover_equilibrium(variant):
    """Eqs. (3.34)-(3.38), (3.42): zero errors at hover give F = 0.9 (m^q + m^p) g (model mass),
    zero moment, level desired attitude."""
    c = GeometricController(VEH, ControllerGains(), variant=variant, model_scale=0.9)
    out = c.update(0.0, _meas(), REF)
    assert out.thrust_N == pytest.approx(0.9 * (1.35 + 0.4) * 9.8, rel=1e-12)
    np.testing.assert_allclose(out.moment_Nm, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.q_des, [1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(out.diagnostics["f_oscil_N"], 0.0, atol=1e-15)
    assert not out.saturated and not out.held
    assert out.rpm.shape == (4,) and np.allclose(out.rpm, out.rpm[0])
    np.testing.assert_allclose(out.motor_thrust_N.sum(), out.thrust_N, rtol=1e-12)


def test_b_equals_c_when_not_maneuvering():
    """Sec. 3.4.2: Controller C uses (3.33) when no maneuver is flown, so it equals B exactly."""
    b = make_controller("B", VEH)
    c = make_controller("C", VEH)
    rng = np.random.default_rng(7)
    for k in range(50):
        m = _meas(quad_position=rng.normal(size=3) * 0.1, quad_velocity=rng.normal(size=3) * 0.2,
                  payload_position=np.array([0.3, -0.1, 1.1]) + rng.normal(size=3) * 0.05,
                  payload_velocity=rng.normal(size=3))
        ob, oc = b.update(0.01 * k, m, REF), c.update(0.01 * k, m, REF)
        for f in ControlOutput.ARRAY_FIELDS:
            np.testing.assert_array_equal(getattr(ob, f[0]), getattr(oc, f[0]))
        assert (ob.thrust_N, ob.thrust_normalized, ob.held, ob.saturated) == \
            (oc.thrust_N, oc.thrust_normalized, oc.held, oc.saturated)
        for key in ob.diagnostics:
            np.testing.assert_array_equal(ob.diagnostics[key], oc.diagnostics[key])


def test_swing_feedback_switch():
    """Controller A: k^oscil = 0 (no oscillation force, payload measurement unused);
    B, C: a swinging payload changes the command."""
    m = _meas(payload_position=np.array([0.4, 0.0, 1.0]), payload_velocity=np.array([1.0, 0, 0]))
    a = make_controller("A", VEH).update(0.0, m, REF)
    c = make_controller("C", VEH).update(0.0, m, REF)
    np.testing.assert_allclose(a.diagnostics["f_oscil_N"], 0.0)
    assert c.diagnostics["f_oscil_N"][0] > 0
    no_payload = {k: v for k, v in m.items() if not k.startswith("payload")}
    a2 = make_controller("A", VEH).update(0.0, no_payload, REF)
    assert not a2.held
    np.testing.assert_array_equal(a2.rpm, a.rpm)


def test_prediction_only_in_c():
    """Sec. 3.4.2: only C predicts a swinging payload reference during a maneuver."""
    ref = replace(REF, acceleration=np.array([2.0, 0, 0]), maneuvering=True)
    outs = {}
    for v in "BC":
        ctl = make_controller(v, VEH)
        for k in range(60):
            outs[v] = ctl.update(0.01 * k, _meas(), ref)
    assert outs["B"].diagnostics["ref_swing_angle_deg"] == 0.0
    assert outs["C"].diagnostics["ref_swing_angle_deg"] > 3.0
    assert outs["C"].payload_ref_position[0] < 0   # the payload lags behind


@pytest.mark.parametrize("bad", [
    {"payload_position": np.array([np.nan, 0, 1])},
    {"quad_quaternion": np.array([np.nan, 0, 0, 0])},
    {"quad_velocity": np.array([np.inf, 0, 0])},
    {"quad_position": None},
    {"quad_body_rate": np.zeros(2)},
])
def test_invalid_measurement_holds_last_command(bad):
    """Safety contract: a NaN/inf/missing measurement never reaches the motors; the last safe
    command is held and flagged, and before any valid update a hover command is held."""
    c = make_controller("C", VEH)
    first = c.update(0.0, _meas(**bad), REF)
    assert first.held
    assert first.problems() == []
    good = c.update(0.01, _meas(quad_position=np.array([0.1, 0, 0])), REF)
    assert not good.held
    held = c.update(0.02, _meas(**bad), REF)
    assert held.held
    np.testing.assert_array_equal(held.rpm, good.rpm)
    assert held.problems() == []


def test_invalid_reference_holds():
    """A reference with NaN is treated like a bad measurement (held, finite)."""
    c = make_controller("C", VEH)
    out = c.update(0.0, _meas(), replace(REF, position=np.array([np.nan, 0, 0])))
    assert out.held and np.all(np.isfinite(out.rpm))


def test_factory_rejects_unknown():
    """make_controller names the bad argument."""
    with pytest.raises(ValueError, match="controller"):
        make_controller("Z", VEH)


def test_bad_shapes_and_yaw_hold():
    """Malformed inputs (2-D arrays, NaN yaw) are invalid input: held, never NaN."""
    c = make_controller("C", VEH)
    out = c.update(0.0, _meas(quad_position=np.zeros((3, 3))), REF)
    assert out.held and np.all(np.isfinite(out.rpm))
    out = c.update(0.0, _meas(), replace(REF, yaw_rad=float("nan")))
    assert out.held and np.all(np.isfinite(out.rpm))


def test_multirate_holds_outer_stages():
    """attitude_rate_hz: stages 1-4 run at rate_hz only; in between f_des is held while the attitude
    stage reacts to the measured attitude and rate."""
    c = GeometricController(VEH, ControllerGains(), variant="C", rate_hz=100.0, attitude_rate_hz=1000.0)
    o0 = c.update(0.0, _meas(), REF)
    o1 = c.update(0.001, _meas(quad_position=np.array([0.5, 0, 0]), quad_body_rate=np.array([0.3, 0, 0])), None)
    np.testing.assert_array_equal(o0.diagnostics["f_des_N"], o1.diagnostics["f_des_N"])
    assert o1.moment_Nm[0] < 0 and not o1.held
    o2 = c.update(0.010, _meas(quad_position=np.array([0.5, 0, 0])), REF)
    assert o2.diagnostics["f_des_N"][0] < o0.diagnostics["f_des_N"][0]     # the position error acts at the next outer tick


def _hover_attitude_mode(variant, cable_length_m, rate_hz, gains=None):
    """Damping ratio of the least damped attitude mode (10-40 rad/s) of the sampled closed loop
    (plant + controller, command held over 1/rate_hz) linearised about hover by central differences."""
    from sim_bridge.plant.dynamics import Plant

    veh = VEH.with_cable(0, unstretched_length_m=cable_length_m)
    plant = Plant(veh)
    plant.reset()
    # the Python controller: its integrators are set below (the compiled kernel keeps them in one array)
    ctrl = make_controller(variant, veh, model_scale=0.9, rate_hz=rate_hz, gains=gains, compiled=False)
    T = 1.0 / rate_hz
    x0 = plant.state_vector.copy()
    g = veh.gravity_m_s2
    # z integral at equilibrium: K_i e_int supplies the weight the 0.9 model misses
    eint_z = -(veh.total_mass_kg - ctrl.model_mass_kg) * g / ctrl.gains.pos_ki_N_per_m_s[2]
    names = (("quad_position", 0, 3), ("quad_velocity", 3, 3), ("payload_position", 6, 3),
             ("payload_velocity", 9, 3), ("quad_body_rate", 12, 3), ("payload_body_rate", 15, 3),
             ("quad_quaternion", 18, 4), ("payload_quaternion", 22, 4))

    def step(z):
        plant.set_state(time_s=1.0, **{n: z[o:o + k] for n, o, k in names})
        ctrl.reset()
        ctrl.update(1.0 - T, _meas(), REF)            # sets the previous-update time only
        ctrl.position.e_int[:] = list(z[26:29])
        ctrl.attitude.e_i[:] = list(z[29:32])
        s = plant.state
        m = {k: np.array(getattr(s, k)) for k in ("quad_position", "quad_velocity", "quad_quaternion",
                                                  "quad_body_rate", "payload_position", "payload_velocity")}
        out = ctrl.update(1.0, m, REF)
        plant.step(T, out.rpm)
        return np.concatenate([plant.state_vector[:26], ctrl.position.e_int, ctrl.attitude.e_i])

    z0 = np.concatenate([x0[:26], [0.0, 0.0, eint_z], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(step(z0), z0, atol=1e-10)      # hover is an equilibrium
    n, eps = len(z0), 1e-6
    jac = np.zeros((n, n))
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = eps
        jac[:, i] = (step(z0 + dz) - step(z0 - dz)) / (2 * eps)
    lam = np.linalg.eigvals(jac)
    lam = lam[np.abs(lam) > 1e-9]
    s = np.log(lam.astype(complex)) / T
    att = s[(s.imag > 10.0) & (s.imag < 40.0)]
    worst = att[np.argmax(att.real)]
    return -worst.real / abs(worst)


def test_sampling_and_oscillation_feedback_take_damping_from_the_attitude_mode():
    """Why Controller C needs a fast loop for Tables 3.3/3.4 (sec. 3.4.4): linearised about hover with
    a 0.4 m cable, the attitude mode (~18 rad/s) of A has zeta 0.13 in the continuous-time limit; C's
    K_d^oscil c_hat_dot term (3.21)-(3.25), a velocity feedback of gain K_d/|c|, lowers it to 0.08, and
    a 100 Hz zero-order hold lowers it to 0.05 (A: 0.10). Without K_d^oscil, C's mode is A's."""
    za_1k = _hover_attitude_mode("A", 0.4, 1000.0)
    zc_1k = _hover_attitude_mode("C", 0.4, 1000.0)
    zc_100 = _hover_attitude_mode("C", 0.4, 100.0)
    za_100 = _hover_attitude_mode("A", 0.4, 100.0)
    zc_nokd = _hover_attitude_mode("C", 0.4, 100.0, ControllerGains().replace(osc_kd_N_s=(0.0, 0.0, 0.0)))
    assert za_1k == pytest.approx(0.132, abs=0.005)
    assert zc_1k == pytest.approx(0.084, abs=0.005)
    assert zc_100 == pytest.approx(0.049, abs=0.005)
    assert za_100 == pytest.approx(0.096, abs=0.005)
    assert zc_nokd == pytest.approx(za_100, abs=0.005)


# ---- added for the mutation report (docs/testing.md)
def test_hover_output_is_the_model_weight_straight_up_with_zero_moment():
    """The safe command before any valid update: F^thrust = (scaled) model weight along -e3, zero body moment,
    four equal rotor speeds, held."""
    c = GeometricController(VEH, ControllerGains(), variant="C", model_scale=0.9)
    out = c.hover_output()
    w = c.model_mass_kg * c.g
    assert out.held and out.thrust_N == pytest.approx(w, rel=1e-12)
    np.testing.assert_allclose(out.moment_Nm, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.rpm, np.full(4, out.rpm[0]), rtol=1e-12)
    np.testing.assert_allclose(out.diagnostics["f_des_N"], [0.0, 0.0, -w], atol=1e-12)
