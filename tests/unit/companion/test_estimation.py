"""Camera payload estimator, thesis eqs. (5.1)-(5.10)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation.camera import CameraPayloadEstimator
from companion.estimation.geometry import solve_depth, taut_cable_length_m
from companion.frames import quat_multiply, quat_normalize, quat_to_rotation
from companion.params import CameraParams, VehicleParams
from sim_bridge.camera.angles import CameraModel


@pytest.fixture(scope="module")
def pelican():
    return VehicleParams.from_toml()


def _random_unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def test_taut_length_includes_static_stretch(pelican):
    """l of eq. (3.20) plus the elastic stretch m^p g / k_1 of the hanging payload (eq. (3.9))."""
    c = pelican.cables[0]
    expected = 1.0 + 0.4 * pelican.gravity_m_s2 / 6283.2 + 0.05
    assert taut_cable_length_m(pelican) == pytest.approx(expected, abs=1e-12)
    assert taut_cable_length_m(pelican) > pelican.pendulum_length_m


def test_depth_is_the_positive_root_of_eq_5_6(pelican):
    """delta from (5.7) is positive and satisfies the quadratic (5.6) / the taut-cable condition (5.5)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        tx, ty = rng.uniform(-1.5, 1.5, 2)
        off = rng.uniform(-0.1, 0.1, 3)
        phi = rng.uniform(-math.pi, math.pi)
        l = rng.uniform(0.3, 2.0)
        d = solve_depth(tx, ty, off, phi, l)
        a = math.cos(phi) * tx - math.sin(phi) * ty
        b = math.sin(phi) * tx + math.cos(phi) * ty
        assert d > 0
        lhs = (off[0] + a * d) ** 2 + (off[1] + b * d) ** 2 + (off[2] + d) ** 2
        assert lhs == pytest.approx(l * l, rel=1e-12)


def test_exact_recovery_on_random_poses(pelican):
    """Noise-free camera on random quadrotor poses, camera offsets r_Q^{cq1} and yaws phi_c:
    eqs. (5.2)-(5.8) recover the payload position to 1e-9 m when the cable is taut at length l."""
    rng = np.random.default_rng(2)
    for trial in range(100):
        veh = pelican.replace(camera=CameraParams(
            offset_from_attachment_m=tuple(rng.uniform(-0.08, 0.08, 3)), yaw_rad=float(rng.uniform(-3, 3))))
        est = CameraPayloadEstimator(veh)
        cam = CameraModel(veh, field_of_view_deg=None)
        q = quat_normalize(np.array([1.0, *rng.normal(scale=0.15, size=3)]))
        r_q = rng.uniform(-10, 10, 3)
        r_iq = quat_to_rotation(q)
        lens_q = np.array(veh.cables[0].quad_attachment_m) + np.array(veh.camera.offset_from_attachment_m)
        # a direction within 40 deg of the lens's optical axis, at distance l from q1
        while True:
            u = _random_unit(rng)
            if u[2] > math.cos(math.radians(40)):
                break
        # |r^{pq1}| = l: the taut cable of eq. (5.5)
        r_pq1_q = est.cable_length_m * u
        r_p = r_q + r_iq @ (np.array(veh.cables[0].quad_attachment_m) + r_pq1_q)
        obs = cam.observe(0.0, {"quad_position": r_q, "quad_quaternion": q, "payload_position": r_p})
        assert obs is not None
        pos, _ = est.update(0.0, *obs, r_q, np.zeros(3), q, np.zeros(3))
        np.testing.assert_allclose(pos, r_p, atol=1e-9)
        np.testing.assert_allclose(est.r_pq1_Q, r_pq1_q, atol=1e-9)
        assert np.linalg.norm(lens_q) < est.cable_length_m


def test_rigid_body_velocity_terms_of_eq_5_9(pelican):
    """A payload fixed in F_Q on a quadrotor translating at v^q and spinning at omega^Q has
    v^p = v^q + R_IQ (omega^Q x (r^{q1} + r^{pq1})) exactly (eq. (5.9) with zero relative rate)."""
    est = CameraPayloadEstimator(pelican)
    cam = CameraModel(pelican, field_of_view_deg=None)
    v_q = np.array([2.0, -1.0, 0.3])
    w = np.array([0.2, -0.3, 0.5])
    r_pq1 = est.cable_length_m * np.array([0.2, 0.1, math.sqrt(1 - 0.05)])
    arm = np.array(pelican.cables[0].quad_attachment_m) + r_pq1
    dt = 0.02
    q = np.array([1.0, 0, 0, 0])
    for k in range(20):
        t = k * dt
        r_q = v_q * t
        r_iq = quat_to_rotation(q)
        r_p = r_q + r_iq @ arm
        obs = cam.observe(t, {"quad_position": r_q, "quad_quaternion": q, "payload_position": r_p})
        pos, vel = est.update(t, *obs, r_q, v_q, q, w)
        np.testing.assert_allclose(pos, r_p, atol=1e-9)
        np.testing.assert_allclose(vel, v_q + r_iq @ np.cross(w, arm), atol=1e-9)
        # integrate the attitude exactly for constant body rate
        ang = np.linalg.norm(w) * dt
        dq = np.array([math.cos(ang / 2), *(math.sin(ang / 2) * w / np.linalg.norm(w))])
        q = quat_multiply(q, dq)


def _pendulum(t, l, amp, omega):
    """Planar small-angle-free kinematics: payload on a circle of radius l below q1, angle amp sin(omega t)."""
    th = amp * math.sin(omega * t)
    thd = amp * omega * math.cos(omega * t)
    r = l * np.array([math.sin(th), 0.0, math.cos(th)])
    v = l * thd * np.array([math.cos(th), 0.0, -math.sin(th)])
    return r, v


def test_velocity_of_a_swinging_payload_follows_the_filtered_rate(pelican):
    """eqs. (5.9)-(5.10): with tau = 0 the finite difference tracks a 15 deg swing to within its
    half-sample lag; with the thesis's tau = 0.125 s the estimate converges to the steady-state
    first-order response (gain 1/sqrt(1+(w tau)^2), lag atan(w tau)) of the true relative velocity."""
    l = taut_cable_length_m(pelican)
    omega = math.sqrt(pelican.gravity_m_s2 / l)
    amp = math.radians(15.0)
    mount = np.array(pelican.cables[0].quad_attachment_m)
    cam = CameraModel(pelican, rate_hz=50.0, field_of_view_deg=None)
    for tau in (0.0, 0.125):
        est = CameraPayloadEstimator(pelican, velocity_filter_tau_s=tau)
        cam.reset()
        errs = []
        for k in range(200):
            t = k / 50.0
            r, v = _pendulum(t, l, amp, omega)
            obs = cam.observe(t, {"quad_position": np.zeros(3), "quad_quaternion": [1, 0, 0, 0],
                                  "payload_position": mount + r})
            _, vel = est.update(t, *obs, np.zeros(3), np.zeros(3), [1, 0, 0, 0], np.zeros(3))
            if t < 1.0:
                continue
            if tau == 0.0:
                # backward difference = velocity half a sample ago, to O(dt^2)
                _, v_mid = _pendulum(t - 0.01, l, amp, omega)
                errs.append(np.linalg.norm(vel - v_mid))
            else:
                gain = 1 / math.sqrt(1 + (omega * tau) ** 2)
                lag = math.atan(omega * tau) / omega + 0.01
                vx_ref = l * amp * omega * gain * math.cos(omega * (t - lag))
                errs.append(abs(vel[0] - vx_ref))
        vmax = l * amp * omega
        bound = 0.01 * vmax if tau == 0.0 else 0.05 * vmax
        assert max(errs) < bound, (tau, max(errs), bound)


def test_hold_between_samples_and_stale_after_max_age(pelican):
    """Between frames the last relative estimate is combined with the current quad pose
    (eq. (5.8)); beyond max_stale_s no estimate is given (fallback to the swing-free reference)."""
    est = CameraPayloadEstimator(pelican, max_stale_s=0.5)
    z = np.zeros(3)
    assert est.estimate(0.0, z, z, [1, 0, 0, 0], z) is None
    est.update(0.0, 0.1, -0.05, z, z, [1, 0, 0, 0], z)
    rel = est.r_pq1_Q.copy()
    moved = np.array([1.0, 2.0, -3.0])
    pos, vel = est.estimate(0.3, moved, np.array([1.0, 0, 0]), [1, 0, 0, 0], z)
    np.testing.assert_allclose(pos, moved + np.array(pelican.cables[0].quad_attachment_m) + rel, atol=1e-12)
    np.testing.assert_allclose(vel, [1.0, 0, 0], atol=1e-12)
    assert est.estimate(0.5, moved, z, [1, 0, 0, 0], z) is not None
    assert est.estimate(0.5001, moved, z, [1, 0, 0, 0], z) is None
    with pytest.raises(ValueError, match="backwards"):
        est.update(-0.1, 0.0, 0.0, z, z, [1, 0, 0, 0], z)
    with pytest.raises(ValueError, match="finite"):
        est.update(1.0, float("nan"), 0.0, z, z, [1, 0, 0, 0], z)


def test_camera_outside_cable_sphere_is_rejected(pelican):
    """eq. (5.7) has a single positive root only when the lens is inside the cable sphere (|r^{cq1}| < l)."""
    veh = pelican.replace(camera=CameraParams(offset_from_attachment_m=(0.0, 0.0, 2.0)))
    with pytest.raises(ValueError, match="offset_from_attachment_m"):
        CameraPayloadEstimator(veh)


def test_fallback_makes_oscillation_error_zero(pelican):
    """After max_stale_s without a frame the source returns c = c^d, c_dot = c_dot^d, for which the
    oscillation errors of eqs. (3.22)-(3.23) vanish (f^oscil = 0: Controller A behaviour)."""
    from companion.estimation.camera import CameraPayloadSource
    from collections import namedtuple
    Ref = namedtuple("Ref", "position velocity")
    src = CameraPayloadSource(pelican, max_stale_s=0.5)
    z = np.zeros(3)
    src.camera_sample(0.0, 0.05, 0.0, z, z, [1, 0, 0, 0], z)
    _, _, ok = src.measurement(0.2, z, z, [1, 0, 0, 0], z)
    assert ok
    ref = Ref(np.array([1.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0]))
    Out = namedtuple("Out", "payload_ref_position payload_ref_velocity")
    out = Out(np.array([0.8, 0.1, 1.0]), np.array([2.1, 0.3, 0.0]))
    r_q, v_q = np.array([1.1, -0.2, 0.05]), np.array([1.9, 0.1, 0.0])
    pos, vel, ok = src.measurement(0.6, r_q, v_q, [1, 0, 0, 0], z, out, ref)
    assert not ok and src.events == [(0.6, "lost")]
    c, cd = pos - r_q, vel - v_q
    c_des, cd_des = out.payload_ref_position - ref.position, out.payload_ref_velocity - ref.velocity
    ch, chd = c / np.linalg.norm(c), c_des / np.linalg.norm(c_des)
    chdot = cd / np.linalg.norm(c) - c * (c @ cd) / np.linalg.norm(c) ** 3
    eps_p = np.cross(ch, np.cross(ch, chd))
    eps_d = chdot - np.cross(np.cross(chd, chdot), ch)
    np.testing.assert_allclose(eps_p, 0, atol=1e-12)
    np.testing.assert_allclose(eps_d, 0, atol=1e-12)
    src.camera_sample(0.7, 0.0, 0.0, z, z, [1, 0, 0, 0], z)
    assert src.measurement(0.7, z, z, [1, 0, 0, 0], z)[2]
    assert src.events[-1] == (0.7, "regained")


# -- Kalman filter on the pendulum model (companion.estimation.kalman) --------------------------------

def _pendulum_samples(pelican, amp_rad=0.05, t_end=4.0, rate=50.0, noise_m=0.002, seed=0):
    """A small-angle pendulum (eq. (3.20)) hanging from a fixed, level quadrotor; r_C^{pc} per frame."""
    from companion.estimation.geometry import taut_cable_length_m
    from companion.pendulum import point_mass_frequency
    l = taut_cable_length_m(pelican)
    w = point_mass_frequency(l, pelican.gravity_m_s2)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(t_end * rate) + 1):
        t = k / rate
        th, thd = amp_rad * np.sin(w * t), amp_rad * w * np.cos(w * t)
        d = l * np.array([np.sin(th), 0.0, np.cos(th)])
        dd = l * thd * np.array([np.cos(th), 0.0, -np.sin(th)])
        out.append((t, d + rng.normal(0, noise_m, 3), d, dd))
    return out


def test_kalman_velocity_beats_finite_difference(pelican):
    """With the same noisy camera positions the pendulum Kalman filter's payload velocity error is well
    below the thesis's low-pass-filtered finite difference (eqs. (5.9)-(5.10)), which lags by its 0.125 s
    time constant (1 mm camera noise, about the angle path's at 1.2 m); the position stays within 3 mm."""
    from companion.estimation.camera import CameraPayloadEstimator
    from companion.estimation.kalman import PendulumKalmanEstimator
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    mount = np.array(pelican.cables[0].quad_attachment_m)
    kf, fd = PendulumKalmanEstimator(pelican), CameraPayloadEstimator(pelican)
    ekf, efd, epos = [], [], []
    for t, meas, d, dd in _pendulum_samples(pelican, amp_rad=0.1, noise_m=0.001):
        pk, vk = kf.update_relative(t, meas, z, z, q, z)
        _, vf = fd.update_relative(t, meas, z, z, q, z)
        if t > 1.0:
            ekf.append(np.linalg.norm(vk - dd))
            efd.append(np.linalg.norm(vf - dd))
            epos.append(np.linalg.norm(pk - (mount + d)))
    assert np.sqrt(np.mean(np.square(ekf))) < 0.6 * np.sqrt(np.mean(np.square(efd)))
    assert np.sqrt(np.mean(np.square(epos))) < 0.003


def test_kalman_predicts_through_gaps_then_declares_dropout(pelican):
    """Between frames and over a short gap the filter predicts with the pendulum model (the position after
    a 0.3 s gap is within 1 cm of the truth); after max_stale_s it returns None (dropout)."""
    from companion.estimation.kalman import PendulumKalmanEstimator
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    mount = np.array(pelican.cables[0].quad_attachment_m)
    kf = PendulumKalmanEstimator(pelican, max_stale_s=0.5)
    samples = _pendulum_samples(pelican, noise_m=0.0005, t_end=6.0)
    for t, meas, d, dd in samples:
        if t <= 3.0:
            kf.update_relative(t, meas, z, z, q, z)
    for t, meas, d, dd in samples:
        if 3.0 < t <= 3.3:
            pos, _ = kf.estimate(t, z, z, q, z)
            assert np.linalg.norm(pos - (mount + d)) < 0.01
    assert kf.estimate(3.51, z, z, q, z) is None


def test_kalman_pendulum_transition_is_exact():
    """F of d_ddot = -w^2 d over dt is the exact harmonic solution (and composes: F(a) F(b) = F(a + b))."""
    from companion.estimation.kalman import pendulum_transition
    a, b = pendulum_transition(3.0, 0.1), pendulum_transition(3.0, 0.25)
    np.testing.assert_allclose(a @ b, pendulum_transition(3.0, 0.35), atol=1e-12)
    x = pendulum_transition(3.0, 0.2) @ np.array([0.1, 0.0])
    np.testing.assert_allclose(x, [0.1 * np.cos(0.6), -0.3 * np.sin(0.6)], atol=1e-12)


def test_source_selects_estimator(pelican):
    """CameraPayloadSource takes the thesis estimator or the Kalman filter; anything else is refused."""
    from companion.estimation.camera import CameraPayloadEstimator, CameraPayloadSource
    from companion.estimation.kalman import PendulumKalmanEstimator
    assert isinstance(CameraPayloadSource(pelican).estimator, CameraPayloadEstimator)
    assert isinstance(CameraPayloadSource(pelican, estimator="kalman").estimator, PendulumKalmanEstimator)
    with pytest.raises(ValueError, match="estimator must be one of"):
        CameraPayloadSource(pelican, estimator="ekf")


# ---- added for the mutation report (docs/testing.md): each pins a survivor of tools/mutation.py
@pytest.mark.parametrize("tan_x,tan_y,offset,yaw", [(0.0, 0.0, (0.999, 0.0, 0.0), 0.0),      # grazing: disc < 0.05
                                                    (0.3, -0.2, (0.02, 0.01, 0.1), 0.4),
                                                    (-0.5, 0.1, (0.0, 0.0, -0.3), -1.0)])
def test_depth_solves_eq_5_6_also_for_a_lens_near_the_cable_sphere(tan_x, tan_y, offset, yaw):
    """delta > 0 is a root of (1 + a^2 + b^2) delta^2 + 2 (a Dx + b Dy + Dz) delta + |D|^2 - l^2 = 0."""
    l = 1.0
    d = solve_depth(tan_x, tan_y, offset, yaw, l)
    c, s = math.cos(yaw), math.sin(yaw)
    a, b = c * tan_x - s * tan_y, s * tan_x + c * tan_y
    dx, dy, dz = offset
    assert d > 0
    assert (1 + a * a + b * b) * d * d + 2 * (a * dx + b * dy + dz) * d + dx * dx + dy * dy + dz * dz - l * l \
        == pytest.approx(0.0, abs=1e-12)


def test_swing_free_payload_is_c_des_and_its_rate_or_straight_below(pelican):
    """Fallback: r^p = r^q + (r^dp - r^dq), v^p = v^q + (v^dp - v^dq); without a controller output the payload
    hangs straight below at rest relative to the quadrotor."""
    from collections import namedtuple

    from companion.estimation.camera import swing_free_payload
    r_q, v_q = np.array([1.1, -0.2, 0.05]), np.array([1.9, 0.1, 0.0])
    pos, vel = swing_free_payload(r_q, v_q, 0.9)
    np.testing.assert_allclose(pos, r_q + [0.0, 0.0, 0.9]) and np.testing.assert_allclose(vel, v_q)
    Ref = namedtuple("Ref", "position velocity")
    Out = namedtuple("Out", "payload_ref_position payload_ref_velocity")
    ref, out = Ref(np.array([1.0, 0.0, 0.0]), np.array([2.0, 0.5, 0.0])), Out(np.array([0.8, 0.1, 1.0]),
                                                                             np.array([2.1, 0.3, 0.2]))
    pos, vel = swing_free_payload(r_q, v_q, 0.9, out, ref)
    np.testing.assert_allclose(pos, r_q + out.payload_ref_position - ref.position, atol=1e-15)
    np.testing.assert_allclose(vel, v_q + out.payload_ref_velocity - ref.velocity, atol=1e-15)


def test_repeated_frame_time_is_accepted_and_ticks_count_requests(pelican):
    """Two frames with the same timestamp are not 'time going backwards'; every measurement request is a tick."""
    from companion.estimation.camera import CameraPayloadSource
    src = CameraPayloadSource(pelican)
    z = np.zeros(3)
    src.camera_sample(0.1, 0.05, 0.0, z, z, [1, 0, 0, 0], z)
    src.camera_sample(0.1, 0.05, 0.0, z, z, [1, 0, 0, 0], z)
    with pytest.raises(ValueError, match="backwards"):
        src.camera_sample(0.05, 0.05, 0.0, z, z, [1, 0, 0, 0], z)
    for k in range(3):
        src.measurement(0.1 + 0.01 * k, z, z, [1, 0, 0, 0], z)
    assert src.ticks == 3


# ---- added for the field-operator mutation run (tools/mutation.py --operators field)
@pytest.mark.parametrize("via_source", [False, True])
def test_default_velocity_filter_is_the_thesis_first_order_lag_started_at_the_first_difference(pelican, via_source):
    """eq. (5.10) with the thesis's tau = 0.125 s (the default, also of CameraPayloadSource): zero before
    two samples, then the first finite difference itself, and after a step of the payload's relative
    velocity the exact first-order response v2 + (v1 - v2) exp(-(t - t_step) / tau). The rate is resolved
    in F_Q through the camera's yaw: with phi_c = +90 deg the image's +x is +y_Q (east on a level,
    north-facing quadrotor) and its +y is -x_Q."""
    from companion.estimation.camera import CameraPayloadSource
    veh = pelican.replace(camera=CameraParams(offset_from_attachment_m=(0.0, 0.0, 0.0), yaw_rad=math.pi / 2))
    if via_source:
        src = CameraPayloadSource(veh)
        sample = src.relative_sample
    else:
        sample = CameraPayloadEstimator(veh).update_relative
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    v1, v2 = np.array([0.3, -0.1, 0.0]), np.array([-0.2, 0.25, 0.05])      # in F_C
    to_ned = lambda v: np.array([-v[1], v[0], v[2]])                        # R_IQ R_QC, phi_c = 90 deg
    p_step = np.array([0.0, 0.0, 1.0]) + v1 * 0.1
    for k in range(16):
        t = 0.02 * k
        r_pc = np.array([0.0, 0.0, 1.0]) + v1 * t if t <= 0.1 + 1e-12 else p_step + v2 * (t - 0.1)
        _, vel = sample(t, r_pc, z, z, q, z)
        if k == 0:
            want = z
        elif t <= 0.1 + 1e-12:
            want = to_ned(v1)
        else:
            want = to_ned(v2 + (v1 - v2) * math.exp(-(t - 0.1) / 0.125))
        np.testing.assert_allclose(vel, want, atol=1e-9, err_msg=f"t = {t}")


@pytest.mark.parametrize("via_source", [False, True])
def test_default_dropout_after_half_a_second(pelican, via_source):
    """The default max_stale_s of the estimator and of CameraPayloadSource is 0.5 s (sec. 5.3's fallback)."""
    from companion.estimation.camera import CameraPayloadSource
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    if via_source:
        src = CameraPayloadSource(pelican)
        src.camera_sample(1.0, 0.05, 0.0, z, z, q, z)
        assert src.measurement(1.5, z, z, q, z)[2]
        assert not src.measurement(1.5001, z, z, q, z)[2]
    else:
        est = CameraPayloadEstimator(pelican)
        est.update(1.0, 0.05, 0.0, z, z, q, z)
        assert est.estimate(1.5, z, z, q, z) is not None
        assert est.estimate(1.5001, z, z, q, z) is None


def test_estimator_settings_and_relative_samples_are_checked(pelican):
    """max_stale_s must be positive and finite, velocity_filter_tau_s non-negative and finite; a relative
    sample r_C^{pc} must be finite, as must its time."""
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="max_stale_s"):
            CameraPayloadEstimator(pelican, max_stale_s=bad)
    for bad in (-0.01, math.inf, math.nan):
        with pytest.raises(ValueError, match="velocity_filter_tau_s"):
            CameraPayloadEstimator(pelican, velocity_filter_tau_s=bad)
    CameraPayloadEstimator(pelican, velocity_filter_tau_s=0.0)
    est = CameraPayloadEstimator(pelican)
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    with pytest.raises(ValueError, match="finite"):
        est.update_relative(0.0, [0.0, math.nan, 1.0], z, z, q, z)
    with pytest.raises(ValueError, match="finite"):
        est.update_relative(math.nan, [0.0, 0.0, 1.0], z, z, q, z)
    assert est.samples == 0


def test_relative_position_is_the_lens_offset_plus_the_yawed_ray_on_the_cable_sphere(pelican):
    """relative_position gives r_C^{pc} = delta (tan_x, tan_y, 1) and r_Q^{pq1} = r_Q^{cq1} + R_QC r_C^{pc}
    (eqs. (5.2), (5.4), (5.7)): with phi_c = +90 deg the image's +x is +y_Q; |r_Q^{pq1}| = l; a non-finite
    tan angle is refused, naming the angles."""
    veh = pelican.replace(camera=CameraParams(offset_from_attachment_m=(0.03, -0.02, 0.01), yaw_rad=math.pi / 2))
    est = CameraPayloadEstimator(veh)
    r_pc, r_pq1 = est.relative_position(0.2, -0.1)
    np.testing.assert_allclose(r_pc / r_pc[2], [0.2, -0.1, 1.0], atol=1e-15)
    np.testing.assert_allclose(r_pq1, [0.03 + 0.1 * r_pc[2], -0.02 + 0.2 * r_pc[2], 0.01 + r_pc[2]], atol=1e-15)
    assert np.linalg.norm(r_pq1) == pytest.approx(est.cable_length_m, rel=1e-12)
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    est.update(0.0, 0.2, -0.1, z, z, q, z)
    np.testing.assert_allclose(est.r_pq1_Q, r_pq1, atol=1e-15)
    for bad in ((math.inf, 0.0), (0.0, math.nan)):
        with pytest.raises(ValueError, match=r"tan="):
            est.update(1.0, *bad, z, z, q, z)


def test_source_measurement_is_the_estimators_position_and_velocity(pelican):
    """From the camera, measurement gives (r^p, v^p, True) as the estimator's estimate: the payload hanging
    below a quadrotor moving north at 2 m/s is at r^q + r^{q1} + r^{pq1} and moves at v^q."""
    from companion.estimation.camera import CameraPayloadSource
    src = CameraPayloadSource(pelican)
    z, q = np.zeros(3), [1.0, 0, 0, 0]
    r_q, v_q = np.array([5.0, -1.0, -10.0]), np.array([2.0, 0.0, 0.0])
    src.camera_sample(0.0, 0.0, 0.0, r_q, v_q, q, z)
    pos, vel, ok = src.measurement(0.1, r_q + 0.1 * v_q, v_q, q, z)
    l = taut_cable_length_m(pelican)
    assert ok
    np.testing.assert_allclose(pos, r_q + 0.1 * v_q + [0.0, 0.0, 0.15 + l], atol=1e-12)
    np.testing.assert_allclose(vel, v_q, atol=1e-12)
