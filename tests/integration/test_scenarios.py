"""Simulations 1-3 of thesis sec. 3.4.3 (closed loop, Controllers A/B/C at 100 Hz) and scenario files."""
import math

import numpy as np
import pytest

from companion.metrics import compute_metrics
from sim_bridge.sim.scenario import Scenario, simulate

METRIC_KEYS = {"controller", "scenario", "max_swing_deg", "residual_swing_deg", "time_to_damp_3deg_s",
               "time_to_damp_1deg_s", "max_xy_error_m", "rms_xy_error_m", "max_quad_displacement_m",
               "max_oscil_force_n", "motor_saturation_fraction", "stable", "sim_time_s", "wall_time_s"}


@pytest.fixture(scope="module")
def sim1():
    sc = Scenario.load("sim1").replace(duration_s=11.0)
    return {c: simulate(sc, c) for c in "ABC"}


@pytest.fixture(scope="module")
def sim2():
    return {c: simulate(Scenario.load("sim2"), c) for c in "ABC"}


@pytest.fixture(scope="module")
def sim3():
    return {c: simulate(Scenario.load("sim3"), c) for c in "BC"}


@pytest.mark.slow
def test_sim1_b_equals_c_and_a_damps_slower(sim1):
    """Sim 1 (Figs. 3.5, 3.6): C's reference swing is zero when holding, so B and C give identical
    histories; A (no swing feedback) takes at least twice as long to damp to +-3 deg."""
    hb, hc = sim1["B"].history, sim1["C"].history
    assert hb.keys() == hc.keys()
    for k in hb:
        np.testing.assert_array_equal(hb[k], hc[k], err_msg=k)
    ta, tc = sim1["A"].metrics["time_to_damp_3deg_s"], sim1["C"].metrics["time_to_damp_3deg_s"]
    assert tc is not None and ta is not None and ta >= 2.0 * tc
    for r in sim1.values():
        assert set(r.metrics) == METRIC_KEYS and r.metrics["stable"]


@pytest.mark.slow
def test_sim2_prediction_tracks_and_input_shaping_works(sim2):
    """Sim 2 (Figs. 3.7-3.10): C tracks the u-turn better than B (max XY error <= 0.7 B's), its swing
    follows the second-order reference (RMS difference < 3 deg), and A's residual swing after the
    7 s maneuver is below 2 deg (input shaping alone)."""
    m = {c: r.metrics for c, r in sim2.items()}
    assert m["C"]["max_xy_error_m"] <= 0.7 * m["B"]["max_xy_error_m"]
    h = sim2["C"].history
    rms = math.sqrt(np.mean((h["swing_angle_deg"] - h["ref_swing_angle_deg"]) ** 2))
    assert rms < 3.0
    assert np.max(h["ref_swing_angle_deg"]) > 10.0         # the reference does swing
    assert m["A"]["residual_swing_deg"] < 2.0
    assert all(x["stable"] for x in m.values())


@pytest.mark.slow
def test_sim3_c_tracks_better_with_same_damping(sim3):
    """Sim 3 (Figs. 3.11-3.15): with a [-2, 4, 0] m/s swing disturbance, between 2 s and 7 s C's RMS XY
    error is at most 0.7x B's, and both damp to +-3 deg within 1 s of each other."""
    rms = {}
    for c, r in sim3.items():
        t, e = r.history["t_s"], r.history["xy_error_m"]
        w = (t >= 2.0) & (t <= 7.0)
        rms[c] = math.sqrt(np.mean(e[w] ** 2))
    assert rms["C"] <= 0.7 * rms["B"]
    tb, tc = (sim3[c].metrics["time_to_damp_3deg_s"] for c in "BC")
    assert abs(tb - tc) <= 1.0


def test_history_columns_and_units():
    """history.csv contract: t_s, swing_angle_deg, ref_swing_angle_deg, xy_error_m, both bodies'
    states and motor commands; rows at 200 Hz as the thesis's simulator."""
    r = simulate(Scenario.load("sim1").replace(duration_s=0.5), "C")
    h = r.history
    for k in ("t_s", "swing_angle_deg", "ref_swing_angle_deg", "xy_error_m", "quad_x_m", "quad_vx_m_s",
              "quad_qw", "payload_x_m", "payload_vz_m_s", "rpm_cmd_0", "rpm_cmd_3", "motor_thrust_0_N",
              "f_oscil_0_N", "f_path_1_N", "saturated"):
        assert k in h, k
    assert np.allclose(np.diff(h["t_s"]), 0.005)
    assert h["t_s"][-1] == pytest.approx(0.5)
    assert all(len(v) == len(h["t_s"]) for v in h.values())


def test_initial_state_and_overrides():
    """Scenario: vehicle overrides reach the plant; Sim 2 starts at [6, 0, 0] m/s; g = 9.8."""
    sc = Scenario.load("sim2")
    veh = sc.vehicle()
    assert veh.gravity_m_s2 == 9.8 and sc.quad_velocity_m_s == (6.0, 0.0, 0.0)
    assert sc.maneuver_end_s == 7.0
    v2 = sc.with_vehicle(cable_length_m=0.6, payload_mass_kg=1.1).vehicle()
    assert v2.cables[0].unstretched_length_m == 0.6 and v2.payload_mass_kg == 1.1
    r = simulate(sc.replace(duration_s=0.05), "A", noise=False)
    assert r.history["quad_vx_m_s"][0] == pytest.approx(6.0)


def test_bad_scenario_files(tmp_path):
    """Bad input: errors name the file and the key."""
    p = tmp_path / "bad.toml"
    p.write_text("duration_s = 5\n[initial]\nquad_velocity = [1, 0, 0]\n")
    with pytest.raises(ValueError, match=r"bad.toml.*\[initial\].*quad_velocity"):
        Scenario.from_toml(p)
    p.write_text("duration_s = -1\n")
    with pytest.raises(ValueError, match="duration_s"):
        Scenario.from_toml(p)
    p.write_text('payload_source = "radar"\n')
    with pytest.raises(ValueError, match="payload_source"):
        Scenario.from_toml(p)
    with pytest.raises(ValueError, match="not found"):
        Scenario.load(tmp_path / "missing.toml")


def test_metrics_definitions():
    """compute_metrics: damping time = first time after which the swing stays inside the band
    (0 if never outside, None if outside at the end); residual = max after the maneuver."""
    t = np.arange(0, 10.0001, 0.5)
    swing = np.where(t < 4.0, 10.0, 0.5)
    h = {"t_s": t, "swing_angle_deg": swing, "quad_x_m": 0.1 * np.sin(t), "quad_y_m": 0 * t,
         "ref_x_m": 0 * t, "ref_y_m": 0 * t}
    m = compute_metrics(h, controller="C", scenario="x", maneuver_end_s=5.0)
    assert set(m) == METRIC_KEYS
    assert m["time_to_damp_3deg_s"] == 4.0 and m["time_to_damp_1deg_s"] == 4.0
    assert m["residual_swing_deg"] == 0.5 and m["max_swing_deg"] == 10.0
    assert m["max_quad_displacement_m"] == pytest.approx(np.max(np.abs(0.1 * np.sin(t))))
    h["swing_angle_deg"] = np.where(t < 9.9, 0.5, 5.0)
    m = compute_metrics(h, controller="C", scenario="x")
    assert m["time_to_damp_3deg_s"] is None
    h["swing_angle_deg"] = 0 * t
    assert compute_metrics(h, controller="C", scenario="x")["time_to_damp_1deg_s"] == 0.0


def test_sim_command_writes_outputs(tmp_path):
    """slungload sim: metrics.json with every key, history.csv with the required columns, PNG figures."""
    import json

    from companion.cli import main
    from companion.flightlog import read_history_csv

    rc = main(["sim", "sim2", "--controller", "C", "--out", str(tmp_path), "--duration", "0.3"])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m) == METRIC_KEYS and m["controller"] == "C" and m["scenario"] == "sim2"
    h = read_history_csv(tmp_path / "history.csv")
    assert {"t_s", "swing_angle_deg", "ref_swing_angle_deg", "xy_error_m"} <= set(h)
    for png in ("swing_angle", "xy_error", "top_view", "oscillation_force", "position_force", "motor_thrusts"):
        assert (tmp_path / f"{png}.png").stat().st_size > 1000


def test_camera_payload_source_runs():
    """--payload-source camera: the sec. 5.3 camera + estimator feed Controller C (stable hold)."""
    r = simulate(Scenario.load("sim1").replace(duration_s=3.0), "C", payload_source="camera")
    assert r.metrics["stable"] and r.metrics["max_swing_deg"] > 30
    assert not np.any(r.history["held"] > 0)


def test_command_from_state_at_t_is_applied_over_the_next_period(monkeypatch):
    """Algorithm 3 sampled at the controller rate: the controller at t_k sees the plant state (and the
    noise) of t_k, and exactly that command is held on the plant over [t_k, t_k+1) - no extra loop
    delay (a one-step delay would cost as much phase as the 100 Hz hold itself)."""
    import sim_bridge.plant.dynamics as plant_mod
    import sim_bridge.plant.payload_noise as sensors_mod
    from companion.control import geometric

    seen, cmds, segs = [], {}, []
    measure0 = sensors_mod.PayloadMeasurementNoise.measure
    update0 = geometric.GeometricController.update
    step0 = plant_mod.Plant.step

    def measure(self, t, state):
        seen.append((t, state.time_s))
        return measure0(self, t, state)

    def update(self, t, m, r):
        out = update0(self, t, m, r)
        cmds[round(t, 9)] = out.rpm.copy()
        return out

    def step(self, dt, rpm):
        segs.append((self.time_s, dt, np.array(rpm, dtype=float)))
        return step0(self, dt, rpm)

    monkeypatch.setattr(sensors_mod.PayloadMeasurementNoise, "measure", measure)
    monkeypatch.setattr(geometric.GeometricController, "update", update)
    monkeypatch.setattr(plant_mod.Plant, "step", step)
    sc = Scenario.load("sim1").replace(duration_s=0.2)
    # the Python loop, whose calls can be watched; the compiled loop equals it bit for bit (test_fast_loop.py)
    simulate(sc, "C", compiled_loop=False, controller_options={"compiled": False})
    assert len(seen) == 21
    assert max(abs(t - ts) for t, ts in seen) < 1e-12
    assert len(segs) == 40                       # 200 Hz history rows: two plant segments per tick
    for t0, dt, rpm in segs:
        tk = math.floor(t0 * 100.0 + 1e-6) / 100.0
        assert t0 + dt <= tk + 0.01 + 1e-12
        np.testing.assert_array_equal(rpm, cmds[round(tk, 9)])
    assert len({tuple(c) for c in cmds.values()}) > 5   # the command does change from tick to tick


def test_rate_that_does_not_divide_the_duration_covers_it():
    """A controller rate that does not divide the duration (333.3 Hz over 0.5 s) still simulates the
    whole duration: the run is not cut short and so not reported as unstable (compute_metrics treats
    an early end as divergence)."""
    sc = Scenario.load("sim1").replace(duration_s=0.5, controller_rate_hz=1000.0 / 3.0)
    r = simulate(sc, "A")
    assert r.error is None
    assert r.history["t_s"][-1] >= 0.5 - 1e-9
    # not cut short (False); 0.5 s of Sim 1's 66 deg swing is too short to judge (None, companion.metrics)
    assert r.metrics["stable"] is not False
