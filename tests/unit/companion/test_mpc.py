"""Tests of the MPC prediction model and Controllers D/E (thesis ch. 4).

Each test names the equation or physical law it checks. Closed-loop tests run
the controller against the sec. 3.2 plant (sim_bridge.plant.dynamics) for a few seconds.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
from dataclasses import replace

from companion.control.interface import Reference
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize

from companion.control import mpc_model as mm
from companion.control.mpc import MPCController, MPCSettings
from companion.frames import euler_to_quat, euler_to_rotation, quat_to_euler, rotation_to_euler
from companion.params import VehicleParams


@pytest.fixture(scope="module")
def vehicle():
    return VehicleParams.from_toml()


@pytest.fixture(scope="module")
def model(vehicle):
    return mm.model_params_from_vehicle(vehicle, 0.9)


@pytest.fixture(scope="module")
def ctrl_e(vehicle):
    return MPCController(vehicle, "E")


def _random_state(rng):
    x = np.zeros(mm.N_STATES)
    x[0:3] = rng.normal(size=3)
    x[3:6] = rng.normal(size=3)
    x[6:9] = rng.uniform(-0.4, 0.4, size=3)
    x[9:12] = rng.normal(scale=0.5, size=3)
    c = np.array([0.3, -0.2, 1.0]) + rng.normal(scale=0.1, size=3)
    x[12:15] = c / np.linalg.norm(c)
    om = rng.normal(size=3)
    x[15:18] = om - x[12:15] * (om @ x[12:15])        # Omega perpendicular to c_hat
    return x


# ----------------------------------------------------------------- model
def test_hover_is_equilibrium(model):
    """Eq. (4.18) (NED form): hover with c_hat = +e3 and u = (m_q + m_p) g / 4 is an equilibrium."""
    x_eq, u_eq = mm.hover_point(model)
    assert np.max(np.abs(mm.dynamics(x_eq, u_eq, model))) < 1e-12
    assert u_eq[0] == pytest.approx(model.total_mass_kg * model.gravity_m_s2 / 4, rel=1e-12)


def test_model_scales_inertial_properties(vehicle, model):
    """Sec. 4.2.3: m^q, m^p and J^q of the prediction model are the true values x 0.9."""
    assert model.quad_mass_kg == pytest.approx(0.9 * vehicle.quad_mass_kg)
    assert model.payload_mass_kg == pytest.approx(0.9 * vehicle.payload_mass_kg)
    assert np.allclose(model.inertia_kg_m2, 0.9 * np.array(vehicle.quad_inertia_kg_m2))
    assert model.rod_length_m == pytest.approx(vehicle.pendulum_length_m)


def test_newton_on_both_bodies(model):
    """Eqs. (4.10), (4.13): the rod force is along c_hat on both bodies (massless inelastic rod).

    With p = r + l c_hat, m_p (pddot - g e3) and m_q (rddot - g e3) - F must both be
    parallel to c_hat, equal and opposite (the tension), and the tension is
    T = m_p/(m_q+m_p) (-c.F + m_q l |Omega|^2).
    """
    rng = np.random.default_rng(3)
    mq, mp, l, g = model.quad_mass_kg, model.payload_mass_kg, model.rod_length_m, model.gravity_m_s2
    for _ in range(5):
        x = _random_state(rng)
        u = rng.uniform(2, 6, size=4)
        xd = mm.dynamics(x, u, model)
        c, om = x[12:15], x[15:18]
        f = (model.mixer_thrust @ u)[0]
        F = -f * euler_to_rotation(*x[6:9])[:, 2]
        cdd = np.cross(xd[15:18], c) + np.cross(om, np.cross(om, c))
        pdd = xd[3:6] + l * cdd
        f_payload = mp * (pdd - g * np.array([0, 0, 1.0]))     # = -T c
        f_quad_rod = mq * (xd[3:6] - g * np.array([0, 0, 1.0])) - F   # = +T c
        assert np.linalg.norm(np.cross(f_payload, c)) < 1e-9
        assert np.allclose(f_payload, -f_quad_rod, atol=1e-9)
        T = mp / (mq + mp) * (-(c @ F) + mq * l * (om @ om))
        assert np.allclose(f_quad_rod, T * c, atol=1e-9)
        # constraints preserved: |c| = 1, c . Omega = 0 (time derivatives vanish)
        assert abs(c @ xd[12:15]) < 1e-12
        assert abs(xd[15:18] @ c + om @ xd[12:15]) < 1e-9


def test_linearisation_matches_finite_differences(model):
    """Eq. (4.19): the complex-step Jacobians equal central differences of the nonlinear model."""
    rng = np.random.default_rng(7)
    for x0, u0 in [mm.hover_point(model), (_random_state(rng), rng.uniform(2, 6, size=4))]:
        A, B = mm.linearize(model, x0, u0)
        h = 1e-6
        An = np.column_stack([(mm.dynamics(x0 + h * e, u0, model) - mm.dynamics(x0 - h * e, u0, model)) / (2 * h)
                              for e in np.eye(mm.N_STATES)])
        Bn = np.column_stack([(mm.dynamics(x0, u0 + h * e, model) - mm.dynamics(x0, u0 - h * e, model)) / (2 * h)
                              for e in np.eye(mm.N_INPUTS)])
        assert np.allclose(A, An, rtol=1e-6, atol=1e-7)
        assert np.allclose(B, Bn, rtol=1e-6, atol=1e-7)


def test_hover_jacobian_hand_derived_entries(model):
    """Eq. (4.18)-(4.19) by hand: d vdot_x/d theta = -g (1 + m_p/m_q), d vdot_x/d c_x = g m_p/m_q,
    d Omegadot_y/d c_x = -g (m_q+m_p)/(m_q l), d vdot_z/d f_i = -1/(m_q+m_p), yaw: k_q/(k_t J_z)."""
    A, B = mm.linearize(model)
    mq, mp, l, g = model.quad_mass_kg, model.payload_mass_kg, model.rod_length_m, model.gravity_m_s2
    assert A[3, 7] == pytest.approx(-g * (1 + mp / mq), rel=1e-12)
    assert A[4, 6] == pytest.approx(g * (1 + mp / mq), rel=1e-12)
    assert A[3, 12] == pytest.approx(g * mp / mq, rel=1e-12)
    assert A[16, 12] == pytest.approx(-g * (mq + mp) / (mq * l), rel=1e-12)
    assert A[12, 16] == 1.0 and A[13, 15] == -1.0            # c_hatdot = Omega x c_hat
    assert np.allclose(B[5], -1.0 / (mq + mp))
    kq_kt = model.mixer_thrust[3, 0]
    assert np.allclose(B[11], np.array([1, 1, -1, -1]) * kq_kt / model.inertia_kg_m2[2])


def test_mixer_is_eq_3_48_and_eq_4_16_yaw_row_flips(vehicle):
    """Eq. (4.16) converted from FLU to FRD flips its m_y and m_z rows; m_y then matches the
    plant's eq. (3.48), the yaw row has the opposite sign (a sign trap of eq. (3.48))."""
    Mf = mm.thrust_mixer(vehicle)
    a = vehicle.arm_length_m
    k = vehicle.k_q_Nm_per_rpm2 / vehicle.k_t_N_per_rpm2
    eq416_flu = np.array([[1, 1, 1, 1], [-a, a, a, -a], [-a, a, -a, a], [k, k, -k, -k]])
    eq416_frd = np.diag([1, 1, -1, -1]) @ eq416_flu
    assert np.allclose(Mf[:3], eq416_frd[:3], rtol=1e-12)
    assert np.allclose(Mf[3], -eq416_frd[3], rtol=1e-12)


def test_zoh_discretisation(model):
    """Eq. (4.1): ZOH gives Ad = expm(A dt), Bd = int_0^dt expm(A s) ds B (checked by quadrature)."""
    A, B = mm.linearize(model)
    dt = 0.01
    Ad, Bd = mm.discretize_zoh(A, B, dt)
    assert np.allclose(Ad, scipy.linalg.expm(A * dt), atol=1e-14)
    Bq = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(A * s) @ B, 0.0, dt, epsabs=1e-14)[0]
    assert np.allclose(Bd, Bq, atol=1e-12)


def test_flat_euler_matches_flatness_module():
    """Appendix A: the vectorised flat Euler references equal companion.control.flatness's R^df."""
    from companion.control.flatness import flat_feedforward
    rng = np.random.default_rng(11)
    acc = rng.normal(scale=4.0, size=(20, 3))
    yaw = rng.uniform(-3, 3, size=20)
    eul = mm.flat_euler(acc, yaw, 9.8)
    for i in range(20):
        R, _, _ = flat_feedforward(acc[i], np.zeros(3), np.zeros(3), yaw[i], 0.0, 0.0, 9.8)
        ref = rotation_to_euler(R)
        assert np.allclose(eul[i], ref, atol=1e-12)


def test_swing_horizon_continues_the_online_prediction(vehicle):
    """Eqs. (3.29)-(3.30): the horizon propagator reproduces SwingPredictor stepping (same model, exact FOH)."""
    from companion.control.swing_prediction import SwingPredictor
    dt = 0.01
    prop = mm.SwingPropagator(vehicle.swing_period_s, dt)
    pred = SwingPredictor(vehicle.pendulum_length_m, vehicle.swing_period_s)
    t = np.arange(0, 0.41, dt)
    acc = np.column_stack([3 * np.sin(2 * t), 2 * np.cos(3 * t), np.zeros_like(t)])
    pred.update(0.0, [0, 0, 0], [0, 0, 0], acc[0], True)
    pred.ex, pred.vx, pred.ey, pred.vy = 0.05, -0.1, -0.02, 0.3
    e0, v0 = np.array([pred.ex, pred.ey]), np.array([pred.vx, pred.vy])
    offs = prop.propagate(e0, v0, acc[:, :2])
    for k in range(1, len(t)):
        pred.update(t[k], [0, 0, 0], [0, 0, 0], acc[k], True)
        assert offs[k - 1] == pytest.approx([pred.ex, pred.ey], abs=1e-12)


def test_cable_direction_is_unit_and_below():
    """Eq. (4.23) with (3.31): c_hat is a unit vector pointing down (NED +z) along the offset."""
    c = mm.cable_direction_from_offsets([[0.3, -0.4], [0.0, 0.0]], 1.0)
    assert np.allclose(np.linalg.norm(c, axis=1), 1.0)
    assert np.allclose(c[0], [0.3, -0.4, math.sqrt(1 - 0.25)])
    assert np.allclose(c[1], [0, 0, 1])


# ------------------------------------------------------------- the QP
def test_condensed_prediction_equals_stepping(ctrl_e):
    """Eqs. (4.4)-(4.5): the condensed prediction equals stepping x+ = A* x + B* u with the
    inputs blocked after the M-th move."""
    c = ctrl_e
    rng = np.random.default_rng(5)
    x0 = _random_state(rng)
    M = c.settings.control_steps
    z = rng.uniform(3, 5, size=(M, 4))
    y = c.predict_outputs(x0, z)
    x = x0.copy()
    for i in range(c.settings.prediction_steps):
        u = z[min(i, M - 1)]
        x = c.x_eq + c.A_d @ (x - c.x_eq) + c.B_d @ (u - c.u_eq)
        assert np.allclose(y[i], c.C @ x, atol=1e-9)


def _hover_meas(vehicle, yaw=0.0, rel_v=(0.0, 0.0, 0.0), pos=(0.0, 0.0, 0.0)):
    att = np.array(vehicle.cables[0].quad_attachment_m)
    l = vehicle.pendulum_length_m
    p = np.array(pos, float)
    return {"quad_position": p, "quad_velocity": np.zeros(3), "quad_quaternion": euler_to_quat(0, 0, yaw),
            "quad_body_rate": np.zeros(3), "payload_position": p + att + np.array([0, 0, l]),
            "payload_velocity": np.array(rel_v, float)}


_HOLD = Reference.hold(np.zeros(3))


def test_qp_solution_is_the_constrained_optimum(vehicle):
    """Eqs. (4.21)-(4.22): OSQP's first move equals an independent solver's optimum of the same QP
    (cost, thrust bounds and the 1 s min-to-max rate bound), including with active bounds."""
    c = MPCController(vehicle, "E")
    out = c.update(0.0, _hover_meas(vehicle, rel_v=(-2, -1, 0), pos=(0.3, -0.2, 0.1)), _HOLD)
    # rebuild the QP the controller solved
    nv = c._n_var
    z = None
    H = c._H
    # gradient from the solver's current vector data (same formula as update)
    x = c._state_from_measurement(_hover_meas(vehicle, rel_v=(-2, -1, 0), pos=(0.3, -0.2, 0.1)))
    N = c.settings.prediction_steps
    yref = np.zeros((N, 12))
    yref[:, 0:3] = -x[0:3]
    yref[:, 9:12] = [0, 0, 1]
    dx0 = x - c.x_eq
    dx0[0:3] = 0
    u_prev = c.u_eq
    q = (c._GtQPhi @ dx0 - c._GtQ @ (yref - c._y_eq).reshape(-1) - c._H_ones * c.u_eq[0]
         - c._Dt_first @ u_prev)
    D = c._D
    lo_rate = np.r_[u_prev - c.du_max_N, np.full(nv - 4, -c.du_max_N)]
    hi_rate = np.r_[u_prev + c.du_max_N, np.full(nv - 4, c.du_max_N)]
    cons = [scipy.optimize.LinearConstraint(D, lo_rate, hi_rate)]
    bounds = scipy.optimize.Bounds(np.full(nv, c.f_min_N), np.full(nv, c.f_max_N))
    res = scipy.optimize.minimize(lambda v: 0.5 * v @ H @ v + q @ v, np.tile(u_prev, nv // 4),
                                  jac=lambda v: H @ v + q, method="trust-constr", bounds=bounds,
                                  constraints=cons, options=dict(gtol=1e-12, xtol=1e-12, maxiter=5000))
    z = res.x
    assert out.diagnostics["solver_status"] == "solved"
    assert np.allclose(out.motor_thrust_N, z[:4], atol=2e-4)
    assert out.diagnostics["rate_limited"]                     # the disturbance drives all motors to the rate bound


def test_thrust_to_rpm_and_bounds(vehicle):
    """Sec. 3.3.4 / eq. (3.46): rpm = sqrt(f / k_t) within [rpm_min, rpm_max]; first move within the
    rate bound (f_max - f_min) dt / 1 s of the model's hover thrust."""
    c = MPCController(vehicle, "D")
    out = c.update(0.0, _hover_meas(vehicle, rel_v=(-2, -1, 0)), _HOLD)
    f = out.motor_thrust_N
    assert np.allclose(vehicle.k_t_N_per_rpm2 * out.rpm ** 2, f, rtol=1e-12)
    assert np.all(out.rpm >= vehicle.rpm_min) and np.all(out.rpm <= vehicle.rpm_max)
    du = (vehicle.thrust_max_N - vehicle.thrust_min_N) * 0.01 / 1.0
    assert c.du_max_N == pytest.approx(du)
    assert np.all(np.abs(f - c.u_eq) <= du * (1 + 1e-12))
    assert np.isclose(out.thrust_N, f.sum())


def test_failure_holds_last_command_and_counts(vehicle):
    """Failure contract: a QP that does not solve (iteration limit) or a missing measurement holds
    the previous command, counts it, warns once, and never outputs NaN."""
    c = MPCController(vehicle, "D", max_iter=1)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        o1 = c.update(0.0, _hover_meas(vehicle, rel_v=(-2, -1, 0)), _HOLD)
        o2 = c.update(0.01, _hover_meas(vehicle, rel_v=(-2, -1, 0)), _HOLD)
    assert o1.held and o2.held and o2.diagnostics["qp_failures"] == 2
    assert o1.diagnostics["solver_status"] != "solved"
    assert np.allclose(o1.motor_thrust_N, c.u_eq)
    assert sum("holding the last command" in str(x.message) for x in w) == 1
    c2 = MPCController(vehicle, "E")
    good = c2.update(0.0, _hover_meas(vehicle), _HOLD)
    bad_meas = dict(_hover_meas(vehicle), payload_position=np.array([np.nan, 0, 1]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o = c2.update(0.01, bad_meas, _HOLD)
    assert o.held and np.allclose(o.rpm, good.rpm)
    assert o.problems() == []


def test_settings_file_errors_name_the_key(tmp_path):
    """Bad weight files raise ValueError naming file, table and key."""
    p = tmp_path / "w.toml"
    p.write_text("[horizon]\nprediction_steps = 20\ncontrol_steps = 3\n[weights]\nposition = [6, 6]\n")
    with pytest.raises(ValueError, match=r"\[weights\] position"):
        MPCSettings.from_toml(p)
    with pytest.raises(ValueError, match="control_steps"):
        MPCSettings(prediction_steps=5, control_steps=6)
    s = MPCSettings.from_toml()
    assert s.output_weights == (6, 6, 6, 2, 2, 2, 2, 2, 1, 9, 9, 9)          # eq. (4.24)
    assert (s.prediction_steps, s.control_steps) == (20, 3)


def _closed_loop_radius(c):
    """Largest |eigenvalue| of the unconstrained linear MPC loop, excluding the uncontrollable
    unit modes (c_z, Omega_z) of the hover linearisation."""
    nu = 4
    Hinv = np.linalg.inv(c._H)
    K = -Hinv[:nu] @ c._GtQPhi
    Ku = Hinv[:nu] @ c._Dt_first
    n = mm.N_STATES
    Acl = np.zeros((n + nu, n + nu))
    Acl[:n, :n] = c.A_d + c.B_d @ K
    Acl[:n, n:] = c.B_d @ Ku
    Acl[n:, :n] = K
    Acl[n:, n:] = Ku
    ev = np.linalg.eigvals(Acl)
    ev = ev[np.abs(ev - 1.0) > 1e-7]
    return float(np.max(np.abs(ev)))


def test_linear_loop_stability_and_matlab_scale_factor(vehicle):
    """The unconstrained linear loop (N=20, M=3, eq. (4.24)) is stable with the move-rate weight
    scaled by the thrust span; with MATLAB's unit scale factor its yaw mode is unstable (doc'd)."""
    assert _closed_loop_radius(MPCController(vehicle, "E")) < 0.9999
    s1 = MPCSettings.from_toml()
    from dataclasses import replace
    assert _closed_loop_radius(MPCController(vehicle, "E", weights=replace(s1, thrust_scale_factor=1.0))) > 1.001


def _plant_yaw_run(vehicle, yaw0, seconds, flip_yaw_row=False, **options):
    from sim_bridge.plant.dynamics import Plant
    plant = Plant(vehicle)
    plant.reset(quad_quaternion=euler_to_quat(0.0, 0.0, yaw0))
    c = MPCController(vehicle, "E", **options)
    if flip_yaw_row:
        from dataclasses import replace
        c.model = replace(c.model, mixer_thrust=c.model.mixer_thrust * np.array([[1], [1], [1], [-1]]))
        c._build()
        c.reset(0.0)
    yaws = []
    for k in range(int(seconds * 100)):
        out = c.update(k * 0.01, plant.state.as_dict(), _HOLD)
        plant.step(0.01, out.rpm)
        yaws.append(quat_to_euler(plant.state.quad_quaternion)[2])
    return np.abs(np.array(yaws))


def test_yaw_is_stable_with_the_plant_mixer_and_unstable_with_the_flipped_row(vehicle):
    """Eq. (3.48) vs (4.16): with the plant's yaw row a 0.05 rad yaw error decays on the plant;
    with the sign-flipped row (eq. (4.16) converted to FRD) yaw runs away."""
    good = _plant_yaw_run(vehicle, 0.05, 3.0)
    assert good[-50:].max() < 1e-3
    bad = _plant_yaw_run(vehicle, 0.01, 2.0, flip_yaw_row=True)
    assert bad[-50:].max() > 0.5


def test_large_yaw_error_needs_the_yaw_governor(vehicle):
    """Rate-bound limit cycle (sec. 4.2.2 bound, 0.2 s horizon): without the yaw-error clip a
    0.1 rad yaw error runs away; with the default 0.05 rad clip a 1 rad error is recovered."""
    free = _plant_yaw_run(vehicle, 0.1, 3.0, yaw_error_limit_rad=None)
    assert free[-100:].max() > 0.5                 # grew from 0.1 rad
    governed = _plant_yaw_run(vehicle, 1.0, 4.5)
    assert governed[-50:].max() < 1e-2


def test_d_equals_e_without_a_maneuver(vehicle):
    """Sec. 4.3: with no requested motion Controller D has no reference swing, so D and E agree."""
    d = MPCController(vehicle, "D")
    e = MPCController(vehicle, "E")
    m = _hover_meas(vehicle, rel_v=(-2, -1, 0), pos=(0.1, 0.0, 0.0))
    od, oe = d.update(0.0, m, _HOLD), e.update(0.0, m, _HOLD)
    assert np.array_equal(od.motor_thrust_N, oe.motor_thrust_N)


def test_controller_d_cable_reference_follows_swing_prediction(vehicle):
    """Eq. (4.23): during an accelerating maneuver D's reference swing is the predicted one
    (non-zero), E's is zero (c_hat = down)."""
    from companion.trajectory import plan
    from companion.shaping import make_shaper
    traj = plan({"position": [0, 0, 0], "velocity": [0, 0, 0]}, {"position": [3, 0, 0], "velocity": [0, 0, 0]},
                4.0, make_shaper("zv", vehicle.swing_period_s))
    d = MPCController(vehicle, "D", reference_fn=traj.sample)
    e = MPCController(vehicle, "E", reference_fn=traj.sample)
    angles = []
    for k in range(120):
        s = traj.sample(k * 0.01)
        ref = Reference.from_sample(s, maneuvering=True)
        m = _hover_meas(vehicle, pos=s.position)
        angles.append((d.update(k * 0.01, m, ref).diagnostics["ref_swing_angle_deg"],
                       e.update(k * 0.01, m, ref).diagnostics["ref_swing_angle_deg"]))
    angles = np.array(angles)
    assert angles[:, 0].max() > 1.0 and np.all(angles[:, 1] == 0.0)


def test_heading_invariance(vehicle):
    """Rotational symmetry about the vertical: hovering at yaw 1 rad (reference yaw 1 rad) with the
    swing disturbance turned by 1 rad gives the same swing history as at yaw 0 (the hover model
    of eq. (4.18) is applied in the heading frame)."""
    from sim_bridge.plant.dynamics import Plant
    hist = []
    for psi in (0.0, 1.0):
        rot = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
        plant = Plant(vehicle)
        plant.reset(quad_quaternion=euler_to_quat(0.0, 0.0, psi),
                    payload_relative_velocity=rot @ np.array([-1.0, -0.5, 0.0]))
        c = MPCController(vehicle, "D")
        ref = replace(_HOLD, yaw_rad=psi)
        sw, pos = [], []
        for k in range(200):
            out = c.update(k * 0.01, plant.state.as_dict(), ref)
            plant.step(0.01, out.rpm)
            sw.append(plant.swing_angle_deg())
            pos.append(rot.T @ plant.state.quad_position)
        hist.append((np.array(sw), np.array(pos)))
    assert np.max(np.abs(hist[0][0] - hist[1][0])) < 1e-5
    assert np.max(np.abs(hist[0][1] - hist[1][1])) < 1e-6
