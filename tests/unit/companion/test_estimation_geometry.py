"""Camera and cable geometry (thesis eqs. (5.3), (5.5)-(5.7)) and the pendulum Kalman filter's model.

Each test states the geometry or physics it checks: the camera's yaw about z_Q in radians and its sign,
the image axes x/y against the quadrotor's, the depth on the cable sphere, the white-acceleration
process noise, the mount point's acceleration and the pendulum hanging from an accelerating mount.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation.camera import CameraPayloadEstimator
from companion.estimation.geometry import camera_rotation, solve_depth, taut_cable_length_m
from companion.estimation.kalman import PendulumKalmanEstimator, pendulum_transition, white_accel_noise
from companion.frames import euler_to_quat, quat_to_rotation
from companion.params import CameraParams, VehicleParams

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
Z3 = np.zeros(3)


@pytest.fixture(scope="module")
def pelican():
    return VehicleParams.from_toml()


# -- R_QC of eq. (5.3) ------------------------------------------------------------------------------

def test_camera_rotation_is_a_yaw_about_z_q_in_radians():
    """phi_c = +90 deg (pi/2 rad) turns the image's x axis onto y_Q and its y axis onto -x_Q; z (the
    optical axis) stays z_Q; pi rad flips both image axes; a proper rotation for any angle."""
    np.testing.assert_allclose(camera_rotation(0.0), np.eye(3), atol=1e-15)
    r = camera_rotation(math.pi / 2)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(camera_rotation(math.pi), np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    for phi in (-2.5, -0.3, 0.7, 3.0):
        r = camera_rotation(phi)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-15)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(camera_rotation(phi) @ camera_rotation(0.4), camera_rotation(phi + 0.4), atol=1e-15)


# -- l: eq. (3.20) plus the static stretch of eq. (3.9) ------------------------------------------------

def test_taut_cable_length_counts_the_whole_attachment_offset_and_scales_the_stretch_with_weight(pelican):
    """l = l_1^0 + m^p g / k_1 + |r_P^{p1}|: the full 3-D attachment offset, and a stretch that doubles
    with g and with the payload's mass."""
    c = pelican.cables[0]
    base = taut_cable_length_m(pelican)
    stretch = pelican.payload_mass_kg * pelican.gravity_m_s2 / c.stiffness_N_per_m
    assert base == pytest.approx(c.unstretched_length_m + stretch + 0.05, abs=1e-12)
    assert taut_cable_length_m(pelican.replace(gravity_m_s2=2 * pelican.gravity_m_s2)) == \
        pytest.approx(base + stretch, abs=1e-12)
    assert taut_cable_length_m(pelican.replace(payload_mass_kg=2 * pelican.payload_mass_kg)) == \
        pytest.approx(base + stretch, abs=1e-12)


# -- delta of eqs. (5.5)-(5.7) -------------------------------------------------------------------------

def _on_sphere(tan_x, tan_y, offset, yaw, l):
    """The payload point D + R_QC delta (tan_x, tan_y, 1) in F_Q relative to q1, for the solved delta."""
    d = solve_depth(tan_x, tan_y, offset, yaw, l)
    return d, np.asarray(offset, dtype=float) + camera_rotation(yaw) @ (d * np.array([tan_x, tan_y, 1.0]))


def test_depth_straight_down_and_along_a_tilted_ray():
    """Lens at the mount point: straight down delta = l; along a ray at theta_x off the axis
    delta = l cos(theta_x) (the tan is of the angle in radians, not degrees); a lens dz below the
    mount on the optical axis sees the payload at delta = l - dz, one dz above at l + dz."""
    l = 1.2
    assert solve_depth(0.0, 0.0, (0.0, 0.0, 0.0), 0.0, l) == pytest.approx(l, abs=1e-12)
    th = math.radians(20.0)
    for tx, ty in ((math.tan(th), 0.0), (-math.tan(th), 0.0), (0.0, math.tan(th)), (0.0, -math.tan(th))):
        assert solve_depth(tx, ty, (0.0, 0.0, 0.0), 0.7, l) == pytest.approx(l * math.cos(th), abs=1e-12)
    assert solve_depth(0.0, 0.0, (0.0, 0.0, 0.1), 0.0, l) == pytest.approx(l - 0.1, abs=1e-12)
    assert solve_depth(0.0, 0.0, (0.0, 0.0, -0.1), 0.0, l) == pytest.approx(l + 0.1, abs=1e-12)


@pytest.mark.parametrize("dz", [0.08, -0.08, 0.0])
def test_depth_with_an_off_centre_lens_tells_the_two_sides_apart(dz):
    """A lens 0.1 m along +x_Q of the mount: a payload seen towards +x is nearer the lens than one seen
    at the same angle towards -x; the solved point lies on the cable sphere on the side it was seen."""
    l = 1.0
    off = (0.1, 0.0, dz)
    t = 0.3
    d_plus, p_plus = _on_sphere(t, 0.0, off, 0.0, l)
    d_minus, p_minus = _on_sphere(-t, 0.0, off, 0.0, l)
    assert d_plus < d_minus
    for p in (p_plus, p_minus):
        assert np.linalg.norm(p) == pytest.approx(l, rel=1e-12)
    assert p_plus[0] > 0.1 and p_minus[0] < 0.1
    # the exact depth from (0.1 + t delta)^2 + (dz + delta)^2 = l^2
    for sign, d in ((1, d_plus), (-1, d_minus)):
        qa, qb, qc = 1 + t * t, 2 * (sign * t * 0.1 + dz), 0.1 ** 2 + dz ** 2 - l * l
        assert d == pytest.approx((-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa), rel=1e-12)


def test_depth_axes_x_y_swap_and_the_camera_yaw_turns_them():
    """Mirror symmetry: swapping the image's x and y together with the lens offset's x and y gives the
    same depth; a camera yawed +90 deg has its image x along y_Q, so a lens offset along y_Q acts as an
    unyawed camera's offset along x_Q (and -90 deg the other way round); the depth scales as a length."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        tx, ty = rng.uniform(-1.0, 1.0, 2)
        dx, dy, dz = rng.uniform(-0.15, 0.15, 3)
        l = rng.uniform(0.5, 2.0)
        assert solve_depth(tx, ty, (dx, dy, dz), 0.0, l) == pytest.approx(solve_depth(ty, tx, (dy, dx, dz), 0.0, l),
                                                                          rel=1e-12)
        # yaw +90: image (tx, ty) is the Q direction (-ty, tx)
        assert solve_depth(tx, ty, (-dy, dx, dz), math.pi / 2, l) == \
            pytest.approx(solve_depth(tx, ty, (dx, dy, dz), 0.0, l), rel=1e-12)
        # yaw -90: image (tx, ty) is the Q direction (ty, -tx)
        assert solve_depth(tx, ty, (dy, -dx, dz), -math.pi / 2, l) == \
            pytest.approx(solve_depth(tx, ty, (dx, dy, dz), 0.0, l), rel=1e-12)
        # the depth is a length: scaling the offset and the cable scales it
        assert solve_depth(tx, ty, (3 * dx, 3 * dy, 3 * dz), 0.0, 3 * l) == \
            pytest.approx(3 * solve_depth(tx, ty, (dx, dy, dz), 0.0, l), rel=1e-12)


@pytest.mark.parametrize("dz", [0.3, -0.3])
def test_depth_puts_the_payload_on_the_cable_sphere_on_both_branches_of_eq_5_7(dz):
    """The positive root for a lens below (B > 0, the cancellation-free form) and above the mount."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        tx, ty = rng.uniform(-1.2, 1.2, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        off = (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), dz)
        d, p = _on_sphere(tx, ty, off, yaw, 1.1)
        assert d > 0
        assert np.linalg.norm(p) == pytest.approx(1.1, rel=1e-12)


# -- the Kalman filter's model --------------------------------------------------------------------------

def test_white_acceleration_noise_is_the_integral_of_the_constant_velocity_model():
    """Q = int_0^dt F(s) G q G^T F(s)^T ds with F(s) = [[1, s], [0, 1]], G = [0, 1]: the discretised white
    acceleration of density q (Simpson's rule is exact for these polynomials)."""
    for q, dt in ((0.3, 0.02), (2.0, 0.5), (0.7, 1.7)):
        s = np.linspace(0.0, dt, 201)
        integrand = np.array([q * np.outer([si, 1.0], [si, 1.0]) for si in s])
        h = s[1] - s[0]
        w = np.ones(len(s))
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        expected = np.tensordot(w, integrand, axes=1) * h / 3.0
        np.testing.assert_allclose(white_accel_noise(q, dt), expected, rtol=1e-12)


def test_free_particle_transition_and_its_limit():
    """omega = 0 (the vertical axis) is the constant-velocity model [[1, dt], [0, 1]], the limit of the
    pendulum's transition as omega -> 0; the pendulum's transition keeps omega^2 d^2 + d_dot^2."""
    dt = 0.3
    np.testing.assert_array_equal(pendulum_transition(0.0, dt), [[1.0, dt], [0.0, 1.0]])
    np.testing.assert_allclose(pendulum_transition(1e-7, dt), pendulum_transition(0.0, dt), atol=1e-12)
    x = pendulum_transition(0.0, dt) @ [0.5, -2.0]
    np.testing.assert_allclose(x, [0.5 - 0.6, -2.0], atol=1e-15)
    w = 2.8
    y = pendulum_transition(w, 0.37) @ [0.04, 0.1]
    assert (w * y[0]) ** 2 + y[1] ** 2 == pytest.approx((w * 0.04) ** 2 + 0.1 ** 2, rel=1e-12)


@pytest.mark.parametrize("name", ["accel_noise_m2_s3", "measurement_std_m", "max_stale_s",
                                  "vertical_accel_noise_m2_s3"])
@pytest.mark.parametrize("bad", [0.0, -0.1, math.inf, math.nan])
def test_kalman_refuses_non_positive_or_non_finite_settings(pelican, name, bad):
    with pytest.raises(ValueError, match=name):
        PendulumKalmanEstimator(pelican, **{name: bad})


def test_kalman_acceleration_filter_time_constant_may_be_zero_but_not_negative(pelican):
    PendulumKalmanEstimator(pelican, accel_filter_tau_s=0.0)
    PendulumKalmanEstimator(pelican, accel_filter_tau_s=0.5)
    for bad in (-0.01, math.inf, math.nan):
        with pytest.raises(ValueError, match="accel_filter_tau_s"):
            PendulumKalmanEstimator(pelican, accel_filter_tau_s=bad)


def _random_camera_vehicle(pelican, rng):
    return pelican.replace(camera=CameraParams(offset_from_attachment_m=tuple(rng.uniform(-0.08, 0.08, 3)),
                                               yaw_rad=float(rng.uniform(-3, 3))))


def test_kalman_tan_angle_sample_recovers_the_payload_like_the_thesis_estimator(pelican):
    """The Kalman filter's tan-angle path (eqs. (5.2), (5.5)-(5.8)): on random quadrotor attitudes, lens
    offsets and camera yaws its first sample is the payload's position, as the thesis estimator's."""
    rng = np.random.default_rng(7)
    for _ in range(30):
        veh = _random_camera_vehicle(pelican, rng)
        kf, th = PendulumKalmanEstimator(veh), CameraPayloadEstimator(veh)
        l = kf.cable_length_m
        q = euler_to_quat(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-3, 3))
        r_iq = quat_to_rotation(q)
        r_q = rng.uniform(-5, 5, 3)
        mount = np.array(veh.cables[0].quad_attachment_m)
        u = np.array([*rng.uniform(-0.4, 0.4, 2), 1.0])
        r_pq1 = l * u / np.linalg.norm(u)
        r_p = r_q + r_iq @ (mount + r_pq1)
        # what the camera sees: r_C^{pc} = R_QC^T (r_Q^{pq1} - r_Q^{cq1})
        r_pc = camera_rotation(veh.camera.yaw_rad).T @ (r_pq1 - np.array(veh.camera.offset_from_attachment_m))
        tan = r_pc[:2] / r_pc[2]
        pos, vel = kf.update(0.0, *tan, r_q, Z3, q, Z3)
        np.testing.assert_allclose(pos, r_p, atol=1e-9)
        np.testing.assert_allclose(kf.r_pq1_Q, r_pq1, atol=1e-9)
        np.testing.assert_allclose(pos, th.update(0.0, *tan, r_q, Z3, q, Z3)[0], atol=1e-9)
        np.testing.assert_allclose(vel, Z3, atol=1e-12)
    with pytest.raises(ValueError, match="finite"):
        kf.update(1.0, math.nan, 0.0, r_q, Z3, q, Z3)
    with pytest.raises(ValueError, match="finite"):
        kf.update(math.inf, 0.0, 0.0, r_q, Z3, q, Z3)
    with pytest.raises(ValueError, match="finite"):
        kf.update_relative(1.0, [0.0, math.nan, 1.0], r_q, Z3, q, Z3)
    with pytest.raises(ValueError, match="finite"):
        kf.update_relative(math.nan, [0.0, 0.0, 1.0], r_q, Z3, q, Z3)


def test_kalman_camera_yaw_and_offset_resolve_image_axes_in_the_quadrotor_frame(pelican):
    """A camera yawed +90 deg 0.05 m ahead of the mount: the image's +x is +y_Q (east on a level,
    north-facing quadrotor), its +y is -x_Q; the lens offset adds in F_Q; a quadrotor yawed +90 deg
    turns x_Q to east."""
    veh = pelican.replace(camera=CameraParams(offset_from_attachment_m=(0.05, 0.0, 0.0), yaw_rad=math.pi / 2))
    mount = np.array(pelican.cables[0].quad_attachment_m)
    kf = PendulumKalmanEstimator(veh)
    pos, _ = kf.update_relative(0.0, [0.1, 0.0, 1.0], Z3, Z3, LEVEL, Z3)
    np.testing.assert_allclose(pos, mount + [0.05, 0.1, 1.0], atol=1e-12)
    kf.reset()
    pos, _ = kf.update_relative(0.0, [0.0, 0.1, 1.0], Z3, Z3, LEVEL, Z3)
    np.testing.assert_allclose(pos, mount + [0.05 - 0.1, 0.0, 1.0], atol=1e-12)
    kf.reset()
    yawed = euler_to_quat(0.0, 0.0, math.pi / 2)
    pos, _ = kf.update_relative(0.0, [0.1, 0.0, 1.0], Z3, Z3, yawed, Z3)
    # F_Q's (0.05, 0.1, 1.0 + 0.15) seen from a quadrotor facing east: north = -y_Q, east = x_Q
    np.testing.assert_allclose(pos, [-0.1, 0.05, 1.15], atol=1e-12)


@pytest.mark.parametrize("axis,rate,expected", [
    (0, 2.0, [0.0, -0.3, 0.0]),     # rolling right: the mount 0.15 m below swings to the left (-y)
    (1, 2.0, [0.3, 0.0, 0.0]),      # pitching nose up: it swings forward (+x)
    (2, 2.0, [0.0, 0.0, 0.0]),      # yawing: a point on the z axis does not move
])
def test_kalman_mount_point_velocity_of_a_rotating_quadrotor(pelican, axis, rate, expected):
    """v^{q1} = v^q + R_IQ (omega^Q x r_Q^{q1}); the first sample's payload velocity is v^{q1} (rate unknown:
    0 relative); on a quadrotor rolled 90 deg both the mount point and its velocity are turned by R_IQ."""
    kf = PendulumKalmanEstimator(pelican)
    w = np.zeros(3)
    w[axis] = rate
    v_q = np.array([1.0, -0.5, 0.2])
    pos, vel = kf.update_relative(0.0, [0.0, 0.0, 1.0], Z3, v_q, LEVEL, w)
    np.testing.assert_allclose(vel, v_q + expected, atol=1e-12)
    kf.reset()
    rolled = euler_to_quat(math.pi / 2, 0.0, 0.0)      # right wing down: z_Q points west (-y_I)
    r_iq = quat_to_rotation(rolled)
    np.testing.assert_allclose(r_iq @ [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], atol=1e-12)
    pos, vel = kf.update_relative(0.0, [0.0, 0.0, 1.0], Z3, v_q, rolled, w)
    np.testing.assert_allclose(pos, r_iq @ [0.0, 0.0, 0.15 + 1.0], atol=1e-12)
    np.testing.assert_allclose(vel, v_q + r_iq @ expected, atol=1e-12)


def test_kalman_mount_acceleration_is_the_first_order_filtered_velocity_difference(pelican):
    """a^{q1} from a quadrotor accelerating at a constant a: with tau = 0 the finite difference is a at
    once (from the second velocity on); with the default tau = 0.02 s it is the step response a (1 - exp(-t / tau)) of the low-pass."""
    a = np.array([1.5, -0.8, -2.0])
    for tau in (0.0, 0.02, None):
        kf = PendulumKalmanEstimator(pelican) if tau is None else PendulumKalmanEstimator(pelican,
                                                                                          accel_filter_tau_s=tau)
        tau_s = 0.02 if tau is None else tau
        t0 = 3.0
        for k in range(8):
            t = t0 + 0.01 * k
            kf.estimate(t, 0.5 * a * (t - t0) ** 2, a * (t - t0), LEVEL, Z3)
            # k = 0: one velocity only, no acceleration yet
            want = (a if k > 0 else Z3) if tau_s == 0.0 else a * (1.0 - math.exp(-(t - t0) / tau_s))
            np.testing.assert_allclose(kf.mount_accel, want, atol=1e-9)


def test_kalman_payload_trails_an_accelerating_mount_at_the_pendulum_equilibrium(pelican):
    """A quadrotor accelerating north at a: the hanging payload's equilibrium is d_N = -a l / g (it trails
    behind, linearised eq. (3.20)); a payload sampled there is predicted to stay there."""
    kf = PendulumKalmanEstimator(pelican, accel_filter_tau_s=0.0)
    l = kf.cable_length_m
    a = np.array([1.2, -0.6, 0.0])
    d_eq = np.array([-a[0] * l / pelican.gravity_m_s2, -a[1] * l / pelican.gravity_m_s2, l])
    mount = np.array(pelican.cables[0].quad_attachment_m)
    kf.estimate(0.0, Z3, Z3, LEVEL, Z3)
    t1 = 0.01
    kf.update_relative(t1, d_eq, 0.5 * a * t1 ** 2, a * t1, LEVEL, Z3)
    for t in (0.11, 0.26, 0.45):
        pos, vel = kf.estimate(t, 0.5 * a * t ** 2, a * t, LEVEL, Z3)
        np.testing.assert_allclose(pos - (0.5 * a * t ** 2 + mount), d_eq, atol=1e-9)
        np.testing.assert_allclose(vel - a * t, Z3, atol=1e-9)


@pytest.mark.parametrize("a_down", [0.0, -3.0, 4.0])
def test_kalman_swing_period_uses_the_effective_gravity_of_the_accelerating_mount(pelican, a_down):
    """d_ddot = -(g_eff / l) d with g_eff = g - a_D: climbing (a_D < 0) the pendulum swings faster,
    sinking slower; half a period after a release at 5 cm north it is at 5 cm south, and the vertical
    axis (constant velocity) keeps its depth."""
    kf = PendulumKalmanEstimator(pelican, accel_filter_tau_s=0.0, max_stale_s=5.0)
    l = kf.cable_length_m
    a = np.array([0.0, 0.0, a_down])
    g_eff = pelican.gravity_m_s2 - a_down
    half_period = math.pi / math.sqrt(g_eff / l)
    mount = np.array(pelican.cables[0].quad_attachment_m)
    kf.estimate(0.0, Z3, Z3, LEVEL, Z3)
    t1 = 0.01
    kf.update_relative(t1, [0.05, 0.0, l], 0.5 * a * t1 ** 2, a * t1, LEVEL, Z3)
    for t, north in ((t1 + half_period, -0.05), (t1 + half_period / 2, 0.0), (t1 + 2 * half_period, 0.05)):
        pos, vel = kf.estimate(t, 0.5 * a * t ** 2, a * t, LEVEL, Z3)
        np.testing.assert_allclose(pos - (0.5 * a * t ** 2 + mount), [north, 0.0, l], atol=1e-9)
    # at the quarter period it passes the bottom at the pendulum's speed omega * amplitude, heading south
    _, vel = kf.estimate(t1 + half_period / 2, 0.5 * a * (t1 + half_period / 2) ** 2, a * (t1 + half_period / 2),
                         LEVEL, Z3)
    np.testing.assert_allclose(vel - a * (t1 + half_period / 2), [-0.05 * math.sqrt(g_eff / l), 0.0, 0.0],
                               atol=1e-9)


def test_kalman_default_dropout_horizon_is_the_thesis_estimators(pelican):
    """Same interface as CameraPayloadEstimator: by default an estimate half a second after the last sample
    still comes, a moment later it is None; a sample after the gap restarts the filter from the camera."""
    kf = PendulumKalmanEstimator(pelican)
    th = CameraPayloadEstimator(pelican)
    assert kf.max_stale_s == th.max_stale_s
    assert kf.estimate(0.0, Z3, Z3, LEVEL, Z3) is None
    assert kf.samples == 0
    l = kf.cable_length_m
    kf.update_relative(1.0, [0.05, 0.0, l], Z3, Z3, LEVEL, Z3)
    kf.update_relative(1.02, [0.05, 0.0, l], Z3, Z3, LEVEL, Z3)
    assert kf.samples == 2
    assert kf.age_s(1.52) == pytest.approx(0.5)
    assert kf.estimate(1.52, Z3, Z3, LEVEL, Z3) is not None
    assert kf.estimate(1.5201, Z3, Z3, LEVEL, Z3) is None
    pos, vel = kf.update_relative(2.5, [-0.03, 0.02, l], Z3, Z3, LEVEL, Z3)
    mount = np.array(pelican.cables[0].quad_attachment_m)
    np.testing.assert_allclose(pos, mount + [-0.03, 0.02, l], atol=1e-12)
    np.testing.assert_allclose(vel, Z3, atol=1e-12)
    assert kf.samples == 3
    kf.reset()
    assert kf.samples == 0 and kf.estimate(2.5, Z3, Z3, LEVEL, Z3) is None


def test_kalman_position_variance_after_a_sample_is_the_cameras(pelican):
    """Measurement model H = [1, 0] with variance measurement_std_m^2: the first sample sets the position
    variance to it on every axis; a second simultaneous sample halves it and averages the two."""
    std = 0.01
    kf = PendulumKalmanEstimator(pelican, measurement_std_m=std)
    # before any sample: per axis (N, E, D) a state [d, d_dot] and its 2 x 2 covariance
    assert kf.x.shape == (3, 2) and kf.P.shape == (3, 2, 2)
    l = kf.cable_length_m
    kf.update_relative(0.0, [0.02, 0.0, l], Z3, Z3, LEVEL, Z3)
    np.testing.assert_allclose(kf.P[:, 0, 0], std ** 2, rtol=1e-12)
    pos, _ = kf.update_relative(0.0, [0.04, 0.01, l + 0.002], Z3, Z3, LEVEL, Z3)
    np.testing.assert_allclose(kf.P[:, 0, 0], std ** 2 / 2, rtol=1e-9)
    mount = np.array(pelican.cables[0].quad_attachment_m)
    np.testing.assert_allclose(pos, mount + [0.03, 0.005, l + 0.001], atol=1e-9)


def test_kalman_vertical_axis_is_the_stiff_cable_a_still_payload_has_no_vertical_rate(pelican):
    """The cable barely stretches: with the default (small) vertical process noise a still payload seen with
    4 mm camera noise at 50 Hz gets a vertical rate within a few cm/s (a plain finite difference of that
    noise is ~0.28 m/s), while its depth stays the camera's to within the noise."""
    kf = PendulumKalmanEstimator(pelican)
    l = kf.cable_length_m
    rng = np.random.default_rng(3)
    vd, pd = [], []
    mount = np.array(pelican.cables[0].quad_attachment_m)
    for k in range(300):
        t = k / 50.0
        pos, vel = kf.update_relative(t, [0.0, 0.0, l] + rng.normal(0.0, 0.004, 3), Z3, Z3, LEVEL, Z3)
        if t > 2.0:
            vd.append(vel[2])
            pd.append(pos[2] - mount[2] - l)
    assert math.sqrt(np.mean(np.square(vd))) < 0.08
    assert math.sqrt(np.mean(np.square(pd))) < 0.004


def test_kalman_defaults_follow_the_camera_through_a_motion_the_pendulum_model_does_not_predict(pelican):
    """The default camera variance is millimetres (the angle path's accuracy): a payload dragged sideways at
    a steady 10 cm/s north, 5 cm/s west (not a free swing) is still followed to within 5 mm after half a
    second of samples at 50 Hz."""
    kf = PendulumKalmanEstimator(pelican)
    l = kf.cable_length_m
    mount = np.array(pelican.cables[0].quad_attachment_m)
    for k in range(101):
        t = k / 50.0
        d = np.array([0.02 + 0.1 * t, -0.05 * t, l])
        pos, _ = kf.update_relative(t, d, Z3, Z3, LEVEL, Z3)
        if t > 0.5:
            assert np.max(np.abs(pos - mount - d)) < 0.005, t
