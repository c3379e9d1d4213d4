"""The compiled tick loop (sim_bridge/sim/fast_loop.py) reproduces the Python loop of ``simulate`` bit for bit.

Reference: ``simulate(..., compiled_loop=False, controller_options={"compiled": False})``, the
Python loop with the Python ``GeometricController`` (the path every thesis number was produced
with). Every history column and every metric (except the wall time) must be identical, not close.
"""
import math

import numpy as np
import pytest

from sim_bridge.sim import fast_loop
from sim_bridge.sim.scenario import Scenario, simulate
from sim_bridge.plant.payload_noise import PayloadMeasurementNoise


def _python(sc, controller, **kw):
    return simulate(sc, controller, compiled_loop=False, controller_options={"compiled": False}, **kw)


def _assert_identical(a, b):
    assert list(a.history) == list(b.history)
    for k in a.history:
        x, y = a.history[k], b.history[k]
        assert x.shape == y.shape, k
        assert np.array_equal(x, y, equal_nan=True), (k, np.nanmax(np.abs(x - y)))
    ma = {k: v for k, v in a.metrics.items() if k != "wall_time_s"}
    mb = {k: v for k, v in b.metrics.items() if k != "wall_time_s"}
    assert ma.keys() == mb.keys()
    for k in ma:
        assert ma[k] == mb[k] or (isinstance(ma[k], float) and math.isnan(ma[k]) and math.isnan(mb[k])), k
    assert a.error == b.error


@pytest.mark.parametrize("name", ["sim1", "sim2", "sim3", "sim4", "sim5", "sim6"])
def test_sims_1_to_6_controller_c_identical(name):
    """Sims 1-3 (sec. 3.4.3, noise on) and 4-6 (sec. 4.3) with Controller C, full length."""
    sc = Scenario.load(name)
    _assert_identical(_python(sc, "C"), simulate(sc, "C"))


@pytest.mark.parametrize("name,controller", [(n, c) for n in ("sim1", "sim2", "sim5") for c in ("A", "B")])
def test_controllers_a_b_identical(name, controller):
    sc = Scenario.load(name).replace(duration_s=3.0)
    _assert_identical(_python(sc, controller), simulate(sc, controller))


def test_diverging_run_identical():
    """Table 3.3's unstable case (C at l0 = 0.2 m, saturated motors): same rows, same error, same metrics."""
    sc = Scenario.load("sim1").with_vehicle(cable_length_m=0.2).replace(duration_s=6.0)
    a, b = _python(sc, "C"), simulate(sc, "C")
    _assert_identical(a, b)
    assert a.history["saturated"].max() == 1.0


@pytest.mark.parametrize("rate", [250.0, 1000.0, 333.3])
def test_other_controller_rates_identical(rate):
    """Rows per tick (200 Hz recording): two at 100 Hz, one every k ticks at 1 kHz; a rate that does not divide."""
    sc = Scenario.load("sim2").replace(duration_s=1.5, controller_rate_hz=rate)
    _assert_identical(_python(sc, "C"), simulate(sc, "C"))


def test_wind_noise_off_and_seed_identical():
    sc = Scenario.load("sim2").replace(duration_s=2.0, plant={"wind_velocity_m_s": [2.0, 1.0, 0.0],
                                                              "wind_gust_amplitude_m_s": 1.0,
                                                              "wind_gust_period_s": 1.3})
    _assert_identical(_python(sc, "C", seed=7), simulate(sc, "C", seed=7))
    _assert_identical(_python(sc, "C", noise=False), simulate(sc, "C", noise=False))


def test_long_run_crosses_blocks_and_reports_progress():
    """More ticks than one compiled block (fast_loop.BLOCK_TICKS); a hold, then two maneuvers, the second
    planned mid-flight from the measured state (Algorithm 4), one at a tick that is not a block edge."""
    sc = Scenario.from_dict({
        "name": "two", "duration_s": 3.0, "controller_rate_hz": 1000.0, "vehicle": {"gravity_m_s2": 9.8},
        "initial": {"quad_velocity_m_s": [1.0, 0.0, 0.0]}, "shaper": {"kind": "zv"},
        "maneuver": [{"start_s": 0.3005, "duration_s": 2.2, "position_m": [1.0, 0.5, 0.0]},
                     {"start_s": 1.9, "duration_s": 2.2, "position_m": [0.0, 1.0, -0.5],
                      "velocity_m_s": [0.5, 0.0, 0.0]}]})
    assert sc.duration_s * 1000.0 > fast_loop.BLOCK_TICKS
    seen = []
    b = simulate(sc, "C", progress=seen.append)
    _assert_identical(_python(sc, "C"), b)
    assert len(seen) >= 10 and seen == sorted(seen) and seen[-1] == pytest.approx(1.0)


def test_ineligible_runs_take_the_python_loop():
    sc = Scenario.load("sim2").replace(duration_s=0.2)
    with pytest.raises(ValueError, match="compiled_loop"):
        simulate(sc, "C", payload_source="camera", compiled_loop=True)
    with pytest.raises(ValueError, match="compiled_loop"):
        simulate(sc, "C", controller_options={"compiled": False}, compiled_loop=True)
    imp = sc.replace(plant={"impulse_time_s": 0.1, "impulse_N_s": [0.5, 0.0, 0.0]})
    with pytest.raises(ValueError, match="compiled_loop"):
        simulate(imp, "C", compiled_loop=True)
    _assert_identical(_python(imp, "C"), simulate(imp, "C"))      # falls back, same numbers


@pytest.mark.parametrize("rate", [100.0, 1000.0, 333.3])
def test_noise_rows_equal_noise(rate):
    n = PayloadMeasurementNoise(5)
    ts = np.arange(int(9 * rate)) / rate
    rows = n.noise_rows(ts)
    ref = PayloadMeasurementNoise(5)
    for k in range(len(ts)):
        assert np.array_equal(rows[k], ref.noise(k / rate)), k
    assert not PayloadMeasurementNoise(5, enabled=False).noise_rows(ts).any()
    with pytest.raises(ValueError):
        n.noise_rows([0.0, -1.0])


def test_sample_rows_equal_sample():
    from companion.shaping import make_shaper
    from companion.trajectory import plan

    for shaper in (make_shaper("2ei", 2.1), make_shaper("zv", 1.7), None):
        tr = plan({"position": [0, 0, 0], "velocity": [6, 0, 0]}, {"position": [3, 7, 0], "velocity": [-3, 0, 0]},
                  7.0, shaper)
        ts = np.arange(-50, 900) / 100.0
        rows = tr.sample_rows(ts)
        for i, t in enumerate(ts):
            assert np.array_equal(rows[i], np.concatenate(tr.sample(float(t)))), (shaper, t)
