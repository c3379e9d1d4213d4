"""Payload measurement noise (thesis sec. 3.2.1, sec. 3.4.3): replayable, filtered, switchable."""
import math

import numpy as np

from companion.control.interface import Measurement
import pytest

from sim_bridge.plant.dynamics import Plant
from sim_bridge.plant.payload_noise import BLOCK, PayloadMeasurementNoise


def test_same_seed_replays_the_same_sequence_in_any_query_order():
    """Sec. 3.4.3: one noise set is reused for every controller compared. The value at time t depends
    only on (seed, t), not on which times were asked before."""
    a, b = PayloadMeasurementNoise(seed=7), PayloadMeasurementNoise(seed=7)
    times = np.arange(0, 3 * BLOCK) / 1000.0
    late_first = [b.noise(t) for t in times[::-1]][::-1]        # b is queried backwards
    forward = [a.noise(t) for t in times]
    np.testing.assert_array_equal(np.array(forward), np.array(late_first))
    assert not np.allclose(PayloadMeasurementNoise(seed=8).samples(100), a.samples(100))


def test_filtered_statistics_match_the_first_order_filter():
    """White N(0, sigma^2) through y[k] = a y[k-1] + (1 - a) x[k], a = exp(-2 pi f_c / f_s): zero mean,
    std sigma sqrt((1 - a) / (1 + a)) and lag-one autocorrelation a (f_c = 31.8 Hz, f_s = 1 kHz)."""
    noise = PayloadMeasurementNoise(seed=1)
    y = noise.samples(400_000)
    a = math.exp(-2 * math.pi * 31.8 / 1000.0)
    assert noise.pole == pytest.approx(a)
    gain = math.sqrt((1 - a) / (1 + a))
    expected = np.array([0.005] * 3 + [0.02] * 3) * gain
    np.testing.assert_allclose(y.std(axis=0), expected, rtol=0.02)
    assert noise.filtered_sigma_position_m == pytest.approx(0.005 * gain)
    # the mean of a correlated sequence: its std is sigma_f sqrt((1 + a) / (1 - a) / n)
    assert np.all(np.abs(y.mean(axis=0)) < 5 * expected * math.sqrt((1 + a) / (1 - a) / len(y)))
    lag1 = np.array([np.corrcoef(y[:-1, i], y[1:, i])[0, 1] for i in range(6)])
    np.testing.assert_allclose(lag1, a, atol=0.01)
    # the first samples already have the stationary spread (the filter starts in steady state)
    starts = np.array([PayloadMeasurementNoise(seed=s).samples(1)[0] for s in range(2000)])
    np.testing.assert_allclose(starts.std(axis=0), expected, rtol=0.08)


def test_noise_is_interpolated_linearly_between_samples():
    """As the thesis's MATLAB interpolated the pre-generated noise for the variable-step solver."""
    noise = PayloadMeasurementNoise(seed=2)
    s = noise.samples(3)
    np.testing.assert_array_equal(noise.noise(0.001), s[1])
    np.testing.assert_allclose(noise.noise(0.00125), s[1] + 0.25 * (s[2] - s[1]), atol=1e-15)


def test_measurement_has_exact_quadrotor_and_noisy_payload_and_one_off_switch():
    """The controller's measurement: quadrotor fields exact, payload position/velocity plus noise;
    enabled=False gives the exact state."""
    plant = Plant.from_toml()
    plant.reset(payload_relative_velocity=(1.0, 0.0, 0.0))
    plant.step(0.01, plant.hover_rpm())
    s = plant.state
    noisy = PayloadMeasurementNoise(seed=3)
    m = noisy.measure(0.01, s)
    assert isinstance(m, Measurement)
    for k in ("quad_position", "quad_velocity", "quad_quaternion", "quad_body_rate"):
        np.testing.assert_array_equal(getattr(m, k), getattr(s, k))
    n = noisy.noise(0.01)
    np.testing.assert_allclose(m.payload_position, s.payload_position + n[:3], atol=0)
    np.testing.assert_allclose(m.payload_velocity, s.payload_velocity + n[3:], atol=0)
    assert np.any(n != 0)
    exact = PayloadMeasurementNoise(seed=3, enabled=False).measure(0.01, s.as_dict())
    np.testing.assert_array_equal(exact.payload_position, s.payload_position)
    np.testing.assert_array_equal(exact.payload_velocity, s.payload_velocity)


def test_bad_arguments_are_value_errors():
    """Contract: bad arguments name themselves."""
    with pytest.raises(ValueError, match="cutoff_hz"):
        PayloadMeasurementNoise(cutoff_hz=0.0)
    with pytest.raises(ValueError, match="seed"):
        PayloadMeasurementNoise(seed=-1)
    with pytest.raises(ValueError, match="t_s"):
        PayloadMeasurementNoise().noise(-1.0)
