"""px4-sim's sensor noise and GPS units against the models they claim (sim_bridge/px4_sim/hil_sensors.py).

IMU: the ADIS16448 model of PX4's Gazebo IMU plugin (RotorS): white noise of density N [unit/sqrt(Hz)]
sampled at rate f has std N sqrt(f); the bias is a first-order Gauss-Markov process with random-walk
density B and correlation time tau, stationary std B sqrt(tau / 2). HIL_GPS carries velocities in cm/s and
course over ground in centidegrees. Seeded, so each figure is the same on every run.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.px4_sim.hil_sensors import HilSensorConfig, HilSensorModel, _GaussMarkov

REST_FORCE = (0.0, 0.0, -9.80)
N = 4000                                  # 16 s at 250 Hz


def _rest_samples(config: HilSensorConfig, seed: int = 7):
    model = HilSensorModel(config, seed=seed)
    s = [model.sample(k, np.eye(3), REST_FORCE, (0.0, 0.0, 0.0), 488.0) for k in range(N)]
    return np.array([x.accel_m_s2 for x in s]), np.array([x.gyro_rad_s for x in s])


def test_white_noise_std_is_density_times_root_rate():
    """Without the bias the sample-to-sample noise is the density over sqrt(period): differences of
    successive samples have std sqrt(2) N sqrt(f) (the slowly moving bias cancels)."""
    c = HilSensorConfig()
    acc, gyro = _rest_samples(c)
    f = c.sensor_rate_hz
    for x, density in ((acc, c.accel_noise_density_m_s2_rthz), (gyro, c.gyro_noise_density_rad_s_rthz)):
        std = np.diff(x, axis=0).std(axis=0) / math.sqrt(2.0)
        assert std == pytest.approx(np.full(3, density * math.sqrt(f)), rel=0.06)


def test_bias_random_walk_and_turn_on_bias_have_their_stated_sizes():
    """The mean over 16 s is the turn-on bias plus the walk: for the seeded draw it lies within a few sigma
    of the turn-on sigma (20 mg, 0.5 deg/s), far below what a unit slip (x100, x1000) would make it."""
    c = HilSensorConfig()
    acc, gyro = _rest_samples(c)
    acc_bias = acc.mean(axis=0) - np.array(REST_FORCE)
    gyro_bias = gyro.mean(axis=0)
    assert np.all(np.abs(acc_bias) < 4.0 * c.accel_turn_on_bias_sigma_m_s2)
    assert np.all(np.abs(gyro_bias) < 4.0 * c.gyro_turn_on_bias_sigma_rad_s)
    assert np.abs(acc_bias).max() > 0.05 * c.accel_turn_on_bias_sigma_m_s2      # the turn-on bias is there
    # over 16 s the walk moves the bias by about B sqrt(T); a random walk 1000x larger would dominate
    drift_acc = np.abs(acc[-500:].mean(axis=0) - acc[:500].mean(axis=0)).max()
    assert drift_acc < 10.0 * c.accel_random_walk_m_s3_rthz * math.sqrt(N / c.sensor_rate_hz) + 0.01


@pytest.mark.parametrize("tau_s, walk", [(300.0, 6.0e-3), (1000.0, 2.0 * 4.0 / 3600.0 / 180.0 * math.pi)])
def test_gauss_markov_bias_has_stationary_std_walk_root_half_tau(tau_s, walk):
    """The discrete Gauss-Markov step keeps a process started at its stationary std there, and decays a
    start value by exp(-dt/tau): both tie the correlation time to what it should be."""
    rng = np.random.default_rng(11)
    sigma = walk * math.sqrt(tau_s / 2.0)
    gm = _GaussMarkov(sigma * rng.standard_normal(20000), tau_s, walk)
    for _ in range(200):
        gm.step(1.0, rng)
    assert gm.value.std() == pytest.approx(sigma, rel=0.04)
    decay = _GaussMarkov(np.ones(1), tau_s, 0.0)
    decay.step(tau_s / 10.0, rng)
    assert decay.value[0] == pytest.approx(math.exp(-0.1), rel=1e-12)


def test_gps_velocities_in_cm_s_and_course_in_centidegrees():
    model = HilSensorModel(HilSensorConfig(noise=False))
    g = model.gps((0.0, 0.0, -10.0), (2.0, -1.5, 0.5))
    assert (g.vn_cm_s, g.ve_cm_s, g.vd_cm_s) == (200, -150, 50)
    assert g.vel_cm_s == 250
    assert g.cog_cdeg == round((math.degrees(math.atan2(-1.5, 2.0)) % 360.0) * 100.0)
    hover = model.gps((0.0, 0.0, -10.0), (0.05, 0.0, 0.0))
    assert hover.cog_cdeg == 65535 and hover.vel_cm_s == 5              # below 0.1 m/s: course unknown


def test_gyro_bias_walk_stays_at_its_density():
    c = HilSensorConfig()
    _, gyro = _rest_samples(c, seed=3)
    drift = np.abs(gyro[-500:].mean(axis=0) - gyro[:500].mean(axis=0)).max()
    assert drift < 10.0 * c.gyro_random_walk_rad_s2_rthz * math.sqrt(N / c.sensor_rate_hz) + 5e-3


def test_imu_defaults_are_the_gazebo_imu_plugins_adis16448_values():
    """PX4's Gazebo IMU plugin (RotorS) defaults, in SI: gyro 3.394e-4 rad/s/sqrt(Hz), walk 3.879e-5
    rad/s^2/sqrt(Hz), tau 1000 s, turn-on 0.0087 rad/s; accel 4e-3 m/s^2/sqrt(Hz), walk 6e-3 m/s^3/sqrt(Hz),
    tau 300 s, turn-on 0.196 m/s^2 (the correlation times are too long to be seen in a test's seconds)."""
    c = HilSensorConfig()
    assert c.gyro_noise_density_rad_s_rthz == pytest.approx(3.3937e-4, rel=1e-3)
    assert c.gyro_random_walk_rad_s2_rthz == pytest.approx(3.8785e-5, rel=1e-3)
    assert c.gyro_bias_correlation_time_s == 1000.0
    assert c.gyro_turn_on_bias_sigma_rad_s == pytest.approx(0.0087, rel=1e-2)
    assert c.accel_noise_density_m_s2_rthz == pytest.approx(4.0e-3)
    assert c.accel_random_walk_m_s3_rthz == pytest.approx(6.0e-3)
    assert c.accel_bias_correlation_time_s == 300.0
    assert c.accel_turn_on_bias_sigma_m_s2 == pytest.approx(0.196)
