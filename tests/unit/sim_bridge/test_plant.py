"""The quadrotor-slung-load plant (thesis sec. 3.2, Algorithm 3): physics and contracts."""
import math

import numpy as np
import pytest

from companion.control.allocation import mixer_matrix
from companion.frames import angle_from_down_deg, quat_from_axis_angle, quat_to_rotation, vee
from companion.params import CableParams, VehicleParams
from sim_bridge.plant.dynamics import NX, Plant, PlantConfig, pack_parameters, reference_rhs, rhs_out

PELICAN = VehicleParams.from_toml()


def held_vehicle(v: VehicleParams = PELICAN, **cable_changes) -> VehicleParams:
    """A quadrotor so heavy (1e6 kg, 1e6 kg m^2) that the payload cannot move it: a fixed pivot.

    k_t is scaled so that hovering (thrust = total weight) needs ~4000 RPM.
    """
    mq = 1.0e6
    kt = (mq + v.payload_mass_kg) * v.gravity_m_s2 / (4 * 4000.0 ** 2)
    out = v.replace(quad_mass_kg=mq, quad_inertia_kg_m2=(1e6, 1e6, 1e6), k_t_N_per_rpm2=kt,
                    k_q_Nm_per_rpm2=kt * 0.01)
    return out.with_cable(0, **cable_changes) if cable_changes else out


def upward_crossing_period(t, y):
    """Mean period between successive upward zero crossings (linear interpolation)."""
    i = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    assert len(tc) >= 3
    return float(np.mean(np.diff(tc)))


def geometric_pd_rpm(plant, kp=2.0, kd=2.5, kr=2.0, kw=0.3):
    """A small position + attitude PD (geometric, SO(3)) holding the origin, eq. (3.48) inverted."""
    v, s = plant.vehicle, plant.state
    f = v.total_mass_kg * (-kp * s.quad_position - kd * s.quad_velocity - np.array([0.0, 0.0, v.gravity_m_s2]))
    r = quat_to_rotation(s.quad_quaternion)
    zb = -f / np.linalg.norm(f)
    yb = np.cross(zb, [1.0, 0.0, 0.0])
    yb /= np.linalg.norm(yb)
    rd = np.column_stack([np.cross(yb, zb), yb, zb])
    moment = -kr * 0.5 * vee(rd.T @ r - r.T @ rd) - kw * s.quad_body_rate
    sq = np.linalg.solve(mixer_matrix(v), np.concatenate(([-f @ r[:, 2]], moment)))
    return np.sqrt(np.clip(sq, 0.0, None))


def random_state(rng, plant):
    x = plant.state_vector
    x[:18] += rng.normal(scale=0.3, size=18)
    x[18:22] = rng.normal(size=4)
    x[22:26] = rng.normal(size=4)
    x[26:30] = rng.uniform(1000, 7000, size=4)
    return x


# ---------------------------------------------------------------------------
def test_compiled_rhs_matches_numpy_reference_rhs():
    """The numba kernel and the numpy reference implement the same eqs. (3.5)-(3.18), (3.46)-(3.48).

    Checked on random states for one and three cables with arbitrary mounts, rotor lag,
    wind drag with gusts, the strict cable model and the Algorithm-3 settling mode.
    """
    rng = np.random.default_rng(3)
    three = PELICAN.replace(cables=(
        CableParams(1.0, 6283.2, 300.0, (0.05, 0.02, 0.15), (0.01, 0.0, -0.05)),
        CableParams(0.9, 3000.0, 100.0, (-0.05, 0.03, 0.12), (-0.02, 0.03, -0.04)),
        CableParams(1.1, 5000.0, 0.0, (0.0, -0.06, 0.1), (0.03, -0.02, -0.05))),
        motor_tau_up_s=0.03, motor_tau_down_s=0.02, payload_inertia_kg_m2=(1e-3, 2e-3, 3e-3))
    configs = [PlantConfig(), PlantConfig(wind_velocity_m_s=(3, -1, 0.5), wind_gust_amplitude_m_s=2.0,
                                          payload_drag_coefficient_N_s2_m2=0.2, cable_model="strict")]
    n_taut = 0
    for vehicle in (PELICAN, three):
        plant = Plant(vehicle)
        for cfg in configs:
            for settling in (False, True):
                p = pack_parameters(vehicle, cfg, settling=settling)
                for _ in range(20):
                    x = random_state(rng, plant)
                    # bring the payload to a random point near the cable length so cables are often taut
                    x[6:9] = x[0:3] + rng.normal(size=3) * 0.1 + [0, 0, 1.2]
                    u = rng.uniform(900, 7000, size=4)
                    t = float(rng.uniform(0, 10))
                    fast = np.zeros(NX)
                    rhs_out(t, x, p, u, fast)
                    ref = reference_rhs(t, x, p, u)
                    np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-9 * np.max(np.abs(ref)))
                    plant._x[:] = x
                    n_taut += int(np.any(plant.cable_tensions() > 0))
    assert n_taut > 20          # the comparison did exercise tension forces


def test_momentum_and_energy_conserved_without_damping_thrust_or_gravity():
    """Newton's third law and the conservative cable of eq. (3.9) with b = 0: with no thrust and
    g = 0, total linear and angular momentum (about the inertial origin) are conserved and
    kinetic + elastic energy drifts < 1e-6 relative over 10 s in the reference mode (solve_ivp,
    rtol 1e-6, atol 1e-8). Two cables with offset mounts, tumbling bodies, cables taut throughout.
    """
    vehicle = PELICAN.replace(
        gravity_m_s2=0.0, rpm_min=0.0, payload_inertia_kg_m2=(2e-3, 1e-3, 1.5e-3),
        cables=(CableParams(1.0, 50.0, 0.0, (0.02, 0.1, 0.15), (0.0, 0.1, -0.05)),
                CableParams(1.0, 50.0, 0.0, (-0.02, -0.1, 0.15), (0.0, -0.1, -0.05))))
    mq, mp = vehicle.quad_mass_kg, vehicle.payload_mass_kg
    rq, rp = np.array([0.3, -0.2, 0.1]), np.array([0.3, -0.2, 0.1 + 1.3])
    com = (mq * rq + mp * rp) / (mq + mp)
    spin = np.array([0.0, 5.0, 0.0])    # the pair orbits its centre of mass, stretching the cables
    for integrator in ("reference", "rk4"):
        plant = Plant(vehicle, PlantConfig(integrator=integrator))
        plant.set_state(quad_position=rq, payload_position=rp,
                        quad_velocity=np.cross(spin, rq - com) + [0.1, 0.2, 0.0],
                        payload_velocity=np.cross(spin, rp - com) + [0.0, 0.3, 0.1],
                        quad_body_rate=spin + [0.2, 0.0, 0.3], payload_body_rate=spin + [0.5, -0.3, 1.0],
                        quad_quaternion=quat_from_axis_angle([1, 0, 0], 0.05),
                        payload_quaternion=quat_from_axis_angle([0, 0, 1], 0.1))
        e0, p0, l0 = plant.total_energy_J(), plant.linear_momentum(), plant.angular_momentum()
        energies, t_min = [], np.inf
        for _ in range(10):
            plant.step(1.0, np.zeros(4))
            energies.append(plant.total_energy_J())
            t_min = min(t_min, plant.cable_tensions().min())
        assert t_min > 1.0                                   # the elastic energy was exercised
        drift = np.max(np.abs(np.array(energies) - e0)) / abs(e0)
        assert drift < 1e-6, (integrator, drift)
        np.testing.assert_allclose(plant.linear_momentum(), p0, atol=1e-9)
        assert np.linalg.norm(plant.angular_momentum() - l0) < 1e-6 * np.linalg.norm(l0), integrator


@pytest.mark.parametrize("payload_attachment", [(0.0, 0.0, 0.0), (0.0, 0.0, -0.05)])
def test_small_swing_period_is_point_mass_pendulum_eq_3_20(payload_attachment):
    """Pivot held fixed, stiff cable, small swing: T_d = 2 pi sqrt(l / g), l = l0 + |r_P^{p1}| (eq. (3.20)), 1%."""
    v = held_vehicle(stiffness_N_per_m=62832.0, payload_attachment_m=payload_attachment)
    plant = Plant(v)
    plant.reset(payload_relative_velocity=(0.05, 0.0, 0.0))
    rpm = plant.hover_rpm()
    period = v.swing_period_s
    n = int(3.5 * period / 0.005)
    t, x = np.zeros(n), np.zeros(n)
    for i in range(n):
        plant.step(0.005, rpm)
        t[i], x[i] = plant.time_s, plant.state.payload_position[0] - plant.state.quad_position[0]
    measured = upward_crossing_period(t, x)
    assert measured == pytest.approx(period, rel=0.01)
    assert plant.swing_angle_deg() < 2.0


def test_rigid_body_pendulum_period_matches_eq_2_76():
    """Payload attached l2 = 0.3 m above its centre of mass with I_p = 2/3 m_p l2^2 (square section):
    the pendulous mode's period matches eq. (2.76) within 2% (and differs from eq. (3.20)).

    Eq. (2.73) as printed has ``4 m^3 l1^3 l2^3 g^2 I_p`` under the root; det(K - w^2 M) of eq. (2.71)
    gives ``4 m^3 l1^3 l2 g^2 I_p`` (eq. (2.74) is consistent with the latter): we use (2.76) directly.
    """
    l2, l0 = 0.3, 0.7
    base = held_vehicle(stiffness_N_per_m=62832.0, unstretched_length_m=l0, payload_attachment_m=(0.0, 0.0, -l2))
    m = base.payload_mass_kg
    ip = 2.0 / 3.0 * m * l2 ** 2
    v = base.replace(payload_inertia_kg_m2=(ip, ip, ip))
    g = v.gravity_m_s2
    k = v.cables[0].stiffness_N_per_m
    l1 = l0 + m * g / k                                   # hanging (stretched) cable
    b = g * l1 * l2 * (l1 + l2) + 2.0 / 3.0 * g * l1 * l2 ** 2
    w2 = math.sqrt((b - math.sqrt(b * b - 8.0 / 3.0 * l1 ** 3 * l2 ** 3 * g ** 2)) / (4.0 / 3.0 * l1 ** 2 * l2 ** 2))
    period_276 = 2 * math.pi / w2
    # excite the pendulous mode alone: its eigenvector of eq. (2.71), (K - w2^2 M) a = 0
    mm = np.array([[m * l1 ** 2, m * l1 * l2], [m * l1 * l2, ip + m * l2 ** 2]])
    kk = np.diag([m * g * l1, m * g * l2])
    a1 = 0.02
    a2 = -(kk[0, 0] - w2 ** 2 * mm[0, 0]) / (kk[0, 1] - w2 ** 2 * mm[0, 1]) * a1
    plant = Plant(v)
    rpm = plant.hover_rpm()
    s = plant.state
    pivot = s.quad_position + np.array(v.cables[0].quad_attachment_m)
    p1 = pivot + l1 * np.array([math.sin(a1), 0.0, math.cos(a1)])
    com = p1 + l2 * np.array([math.sin(a2), 0.0, math.cos(a2)])
    plant.set_state(payload_position=com, payload_quaternion=quat_from_axis_angle([0, 1, 0], a2),
                    payload_velocity=(0, 0, 0), payload_body_rate=(0, 0, 0))
    n = int(3.5 * period_276 / 0.005)
    t, x = np.zeros(n), np.zeros(n)
    for i in range(n):
        plant.step(0.005, rpm)
        t[i], x[i] = plant.time_s, plant.state.payload_position[0] - pivot[0]
    measured = upward_crossing_period(t, x)
    assert measured == pytest.approx(period_276, rel=0.02)
    assert abs(measured - v.swing_period_s) > 0.03 * v.swing_period_s   # the offset matters here


def test_hover_settling_stretches_cable_to_l0_plus_mg_over_k():
    """Algorithm 3: thrust (m^q + m^p) g, m_Q^T = -m^{Cq}; the settled cable length is l0 + m^p g / k (1e-4 m)
    and, holding the hover RPM, the vehicle then stays put."""
    plant = Plant.from_toml()
    v = plant.vehicle
    c = v.cables[0]
    expected = c.unstretched_length_m + v.payload_mass_kg * v.gravity_m_s2 / c.stiffness_N_per_m
    assert abs(plant.cable_lengths_m()[0] - expected) < 1e-4
    assert plant.cable_tensions()[0] == pytest.approx(v.payload_mass_kg * v.gravity_m_s2, rel=1e-9)
    plant.reset(quad_position=(1.0, -2.0, -3.0))
    assert plant.time_s == 0.0
    np.testing.assert_allclose(plant.state.payload_position - plant.state.quad_position,
                               [0.0, 0.0, expected + 0.15 + 0.05], atol=1e-9)
    rpm = plant.hover_rpm()
    np.testing.assert_allclose(mixer_matrix(v) @ rpm ** 2, [v.total_mass_kg * v.gravity_m_s2, 0, 0, 0], atol=1e-9)
    for _ in range(200):
        plant.step(0.01, rpm)
    np.testing.assert_allclose(plant.state.quad_position, [1.0, -2.0, -3.0], atol=1e-9)
    assert plant.swing_angle_deg() < 1e-6


def test_multi_cable_hover_equilibrium_balances_forces_and_moments():
    """Algorithm 3 with two asymmetric cables: at the settled state the tensions carry m^p g and exert no
    net moment on the payload (static equilibrium of eqs. (3.5)-(3.17))."""
    v = PELICAN.replace(payload_inertia_kg_m2=(1e-3, 1e-3, 1e-3), cables=(
        CableParams(1.0, 6283.2, 300.0, (0.1, 0.0, 0.15), (0.05, 0.0, -0.05)),
        CableParams(1.01, 4000.0, 300.0, (-0.1, 0.02, 0.15), (-0.05, 0.0, -0.05))))
    plant = Plant(v)
    from sim_bridge.plant.dynamics import reference_cable_terms
    tensions, lengths, f_c, m_cq, m_cp = reference_cable_terms(plant.state_vector, plant.parameters)
    assert np.all(tensions > 0)
    np.testing.assert_allclose(f_c, [0, 0, v.payload_mass_kg * v.gravity_m_s2], atol=1e-8)
    np.testing.assert_allclose(m_cp, 0.0, atol=1e-9)
    for c, t, l in zip(v.cables, tensions, lengths):
        assert l == pytest.approx(c.unstretched_length_m + t / c.stiffness_N_per_m, abs=1e-9)


def test_thrown_payload_goes_slack_and_recovers_without_blow_up():
    """Eq. (3.9): tension is never negative; a payload thrown upwards flies slack (T = 0) and the
    cable catches it again (T > 0) with states staying finite and bounded, for both cable models."""
    for model in ("thesis", "strict"):
        plant = Plant.from_toml(cable_model=model)
        plant.reset(payload_relative_velocity=(0.5, 0.0, -4.0))
        rpm = plant.hover_rpm()
        tensions = []
        for _ in range(3000):
            plant.step(0.001, rpm)
            tensions.append(plant.cable_tensions()[0])
            x = plant.state_vector
            assert np.all(np.isfinite(x))
        tensions = np.array(tensions)
        assert tensions.min() >= 0.0
        slack = np.nonzero(tensions == 0.0)[0]
        assert len(slack) > 100                               # a long slack flight
        assert np.any(tensions[slack[-1]:] > 0.0)             # and taut again afterwards
        s = plant.state
        assert np.linalg.norm(s.payload_position - s.quad_position) < 1.5
        assert np.linalg.norm(s.payload_velocity) < 20 and np.linalg.norm(s.quad_body_rate) < 50


def test_fixed_step_and_reference_agree_within_1mm_over_10s():
    """RK4 at 1 kHz and solve_ivp (rtol 1e-6, atol 1e-8) give the same 10 s closed-loop flight with a
    swinging payload (initial relative velocity 1.5 m/s): quadrotor positions agree within 1 mm,
    and both keep unit quaternions to 1e-9."""
    runs = {}
    for integrator in ("rk4", "reference"):
        plant = Plant.from_toml(integrator=integrator)
        plant.reset(payload_relative_velocity=(1.5, 0.5, 0.0))
        traj, swing, qerr = [], 0.0, 0.0
        for _ in range(500):                                  # controller at 50 Hz
            plant.step(0.02, geometric_pd_rpm(plant))
            s = plant.state
            traj.append(s.quad_position.copy())
            swing = max(swing, plant.swing_angle_deg())
            qerr = max(qerr, abs(np.linalg.norm(s.quad_quaternion) - 1), abs(np.linalg.norm(s.payload_quaternion) - 1))
        assert swing > 15.0                                   # the payload really swung
        assert qerr < 1e-9
        runs[integrator] = np.array(traj)
    assert np.max(np.abs(runs["rk4"])) > 0.02                 # and the quadrotor really moved
    assert np.max(np.linalg.norm(runs["rk4"] - runs["reference"], axis=1)) < 1e-3


def test_quaternions_stay_unit_while_tumbling():
    """Quaternion kinematics (3.18) with renormalisation each step: |q| = 1 within 1e-9 while both bodies spin fast."""
    plant = Plant.from_toml()
    plant.set_state(quad_body_rate=(8.0, -5.0, 12.0), payload_body_rate=(30.0, 10.0, -20.0))
    rpm = plant.hover_rpm()
    for _ in range(2000):
        plant.step(0.001, rpm)
        s = plant.state
        assert abs(np.linalg.norm(s.quad_quaternion) - 1.0) < 1e-9
        assert abs(np.linalg.norm(s.payload_quaternion) - 1.0) < 1e-9


def test_motor_forces_and_moments_follow_eq_3_48_and_clip():
    """Rotor i gives k_t Omega_i^2 along -z_Q and the eq. (3.48) moments; commands are clipped to
    [Omega_min, Omega_max]."""
    plant = Plant.from_toml()
    v = plant.vehicle
    roll = quat_from_axis_angle([1, 1, 0], 0.3)
    plant.set_state(quad_quaternion=roll)
    x, p = plant.state_vector, plant.parameters
    u0, u1 = np.full(4, 4000.0), np.array([4200.0, 3900.0, 5000.0, 3000.0])
    d0, d1 = np.zeros(NX), np.zeros(NX)
    rhs_out(0.0, x, p, u0, d0)
    rhs_out(0.0, x, p, u1, d1)
    w0, w1 = mixer_matrix(v) @ u0 ** 2, mixer_matrix(v) @ u1 ** 2
    z_body = quat_to_rotation(roll)[:, 2]
    np.testing.assert_allclose(d1[3:6] - d0[3:6], -(w1[0] - w0[0]) * z_body / v.quad_mass_kg, atol=1e-12)
    np.testing.assert_allclose(d1[12:15] - d0[12:15], (w1[1:] - w0[1:]) / np.array(v.quad_inertia_kg_m2), atol=1e-12)
    plant.step(0.001, [0.0, 1e5, 5000.0, -3.0])
    np.testing.assert_array_equal(plant.commanded_rpm(), [v.rpm_min, v.rpm_max, 5000.0, v.rpm_min])
    np.testing.assert_array_equal(plant.motor_rpm(), plant.commanded_rpm())     # no lag by default
    np.testing.assert_allclose(plant.motor_thrusts_N(), v.k_t_N_per_rpm2 * plant.motor_rpm() ** 2)


def test_rotor_lag_is_first_order_with_separate_up_and_down_time_constants():
    """Optional rotor lag: after one time constant the speed has covered 1 - 1/e of a step, with
    tau_up when speeding up and tau_down when slowing down; motor_lag=False turns it off."""
    v = PELICAN.replace(motor_tau_up_s=0.05, motor_tau_down_s=0.02)
    plant = Plant(v)
    hover = plant.hover_rpm()
    np.testing.assert_allclose(plant.motor_rpm(), hover)
    plant.step(0.05, hover + 1000.0)
    np.testing.assert_allclose(plant.motor_rpm(), hover + 1000.0 * (1 - math.exp(-1)), rtol=1e-7)
    plant.reset()
    plant.step(0.02, hover - 1000.0)
    np.testing.assert_allclose(plant.motor_rpm(), hover - 1000.0 * (1 - math.exp(-1)), rtol=1e-7)
    fast_rotor = Plant(PELICAN.replace(motor_tau_up_s=1e-4))     # RK4 step capped at 2 tau for stability
    assert fast_rotor.physics_step_s <= 2e-4 + 1e-15
    fast_rotor.step(0.01, hover + 1000.0)
    np.testing.assert_allclose(fast_rotor.motor_rpm(), hover + 1000.0 * (1 - math.exp(-100)), rtol=1e-9)
    off = Plant(v, PlantConfig(motor_lag=False))
    off.step(0.001, hover + 1000.0)
    np.testing.assert_allclose(off.motor_rpm(), hover + 1000.0)


def test_impulse_on_payload_changes_momentum_by_the_impulse():
    """An impulse J on the payload at impulse_time_s changes the total linear momentum by J
    (cable forces are internal), relative to the same run without it."""
    j = (0.8, -0.4, 0.2)
    runs = []
    for cfg in (PlantConfig(), PlantConfig(impulse_time_s=0.1235, impulse_N_s=j)):
        plant = Plant(PELICAN, cfg)
        rpm = plant.hover_rpm()
        for _ in range(13):
            plant.step(0.01, rpm)
        runs.append(plant)
    np.testing.assert_allclose(runs[1].linear_momentum() - runs[0].linear_momentum(), j, atol=1e-5)
    assert runs[1].time_s == pytest.approx(0.13)


def test_wind_drag_on_payload_is_quadratic_and_deflects_it_downwind():
    """Payload drag f = c |v_air| v_air with v_air = wind(t) - v^p; a held pivot in steady wind
    hangs at atan(c w^2 / (m^p g)) from the vertical."""
    c, w = 0.05, 4.0
    cfg = PlantConfig(wind_velocity_m_s=(w, 0.0, 0.0), payload_drag_coefficient_N_s2_m2=c,
                      wind_gust_amplitude_m_s=1.0, wind_gust_period_s=2.0)
    plant = Plant(PELICAN, cfg)
    np.testing.assert_allclose(plant.wind_velocity_m_s(0.5), [w + 1.0, 0, 0])
    x, p = plant.state_vector, plant.parameters
    p_nowind = pack_parameters(PELICAN, PlantConfig())
    d, d0 = np.zeros(NX), np.zeros(NX)
    rhs_out(0.5, x, p, plant.hover_rpm(), d)
    rhs_out(0.5, x, p_nowind, plant.hover_rpm(), d0)
    np.testing.assert_allclose((d - d0)[9:12] * PELICAN.payload_mass_kg, [c * (w + 1) ** 2, 0, 0], atol=1e-12)
    v = held_vehicle()
    steady = Plant(v, cfg.replace(wind_gust_amplitude_m_s=0.0))
    rpm = steady.hover_rpm()
    for _ in range(600):
        steady.step(0.05, rpm)
    expected = math.degrees(math.atan(c * w * w / (v.payload_mass_kg * v.gravity_m_s2)))
    assert steady.swing_angle_deg() == pytest.approx(expected, abs=0.1)
    assert steady.state.payload_position[0] > steady.state.quad_position[0]


def test_swing_angle_is_eq_3_49_from_the_quadrotor_mount():
    """Eq. (3.49): the swing angle is measured from the quadrotor's mount R_IQ r_Q^{q1} to the payload
    centre of mass, against the inertial z axis."""
    plant = Plant.from_toml()
    tilt = quat_from_axis_angle([0, 1, 0], 0.4)
    mount = quat_to_rotation(tilt) @ np.array([0, 0, 0.15])
    angle = math.radians(25.0)
    plant.set_state(quad_quaternion=tilt, payload_position=mount + 1.0 * np.array([0, math.sin(angle), math.cos(angle)]))
    assert plant.swing_angle_deg() == pytest.approx(25.0, abs=1e-9)
    assert plant.diagnostics()[0] == pytest.approx(25.0, abs=1e-9)
    s = plant.state
    r_cable = s.payload_position - quat_to_rotation(s.quad_quaternion) @ np.array([0, 0, 0.15]) - s.quad_position
    assert plant.swing_angle_deg() == pytest.approx(float(angle_from_down_deg(r_cable)), abs=1e-12)


def test_bad_inputs_raise_value_errors_naming_the_argument():
    """Contract: bad arguments are ValueErrors that name the argument."""
    plant = Plant.from_toml()
    with pytest.raises(ValueError, match="quad_position"):
        plant.reset(quad_position=(1.0, 2.0))
    with pytest.raises(ValueError, match="dt"):
        plant.step(0.0, plant.hover_rpm())
    with pytest.raises(ValueError, match="dt"):
        plant.step(float("nan"), plant.hover_rpm())
    with pytest.raises(ValueError, match="rpm"):
        plant.step(0.01, [4000.0, float("nan"), 4000.0, 4000.0])
    with pytest.raises(ValueError, match="rpm"):
        plant.step(0.01, [4000.0, 4000.0])
    with pytest.raises(ValueError, match="integrator"):
        PlantConfig(integrator="euler")
    with pytest.raises(ValueError, match="unknown plant setting"):
        PlantConfig.from_dict({"wind_speed": 3})
    assert PlantConfig.from_dict({"wind_velocity_m_s": [1, 2, 3]}).wind_velocity_m_s == (1.0, 2.0, 3.0)


def test_reset_with_a_posed_quadrotor_keeps_cables_at_their_settled_length():
    """Alg. 3 + eq. (3.11): a yawed or tilted start keeps the settled cable length (no jolt)."""
    from companion.frames import quat_from_axis_angle
    plant = Plant.from_toml()
    plant.reset()
    l_level, t_level = plant.cable_lengths_m().copy(), plant.cable_tensions().copy()
    for q in (quat_from_axis_angle([0, 0, 1], 1.2), quat_from_axis_angle([1, 0.3, 0], 0.2)):
        plant.reset(quad_quaternion=q)
        np.testing.assert_allclose(plant.cable_lengths_m(), l_level, atol=1e-12)
        np.testing.assert_allclose(plant.cable_tensions(), t_level, rtol=1e-9, atol=1e-9)


# ---- added for the mutation report (docs/testing.md)
def test_cable_rate_bound_is_the_larger_of_damping_and_stiffness_rates():
    """max(sum b_N / m_eff, sqrt(sum k_N / m_eff), 1) with 1/m_eff = 1/m^q + 1/m^p + |r^q|^2/min J^q
    + |r^p|^2/min J^p: for the shipped cable (stiffness dominates) and a heavily damped, soft one."""
    import math

    from companion.params import VehicleParams
    from sim_bridge.plant.dynamics import cable_rate_bound
    v0 = VehicleParams.from_toml()

    def bound(v):
        beta = om2 = 0.0
        for c in v.cables:
            inv_m = (1 / v.quad_mass_kg + 1 / v.payload_mass_kg
                     + np.dot(c.quad_attachment_m, c.quad_attachment_m) / min(v.quad_inertia_kg_m2)
                     + np.dot(c.payload_attachment_m, c.payload_attachment_m) / min(v.payload_inertia_kg_m2))
            beta, om2 = beta + c.damping_N_s_per_m * inv_m, om2 + c.stiffness_N_per_m * inv_m
        return beta, math.sqrt(om2)

    for v in (v0, v0.with_cable(0, damping_N_s_per_m=500.0, stiffness_N_per_m=10.0)):
        beta, om = bound(v)
        assert cable_rate_bound(v) == pytest.approx(max(beta, om, 1.0), rel=1e-12)
    beta, om = bound(v0.with_cable(0, damping_N_s_per_m=500.0, stiffness_N_per_m=10.0))
    assert beta > om                                  # the damped case really exercises the damping term
