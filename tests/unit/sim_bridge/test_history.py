"""Run histories (sim_bridge.sim.history): column names with units, values, CSV round trip."""
import numpy as np

from companion.flightlog import read_history_csv
from companion.params import CableParams, VehicleParams
from companion.history_schema import plant_columns as plant_column_names
from sim_bridge.sim.history import HistoryRecorder
from sim_bridge.plant.dynamics import Plant


def test_columns_hold_the_plant_state_outputs_and_extras_and_round_trip_csv(tmp_path):
    """Each row records both bodies' states, cable tension (eq. 3.9), swing angle (eq. 3.49), actual
    rotor speeds and thrusts (eq. 3.46), then the extras; the CSV has a header with units."""
    plant = Plant.from_toml()
    plant.reset(payload_relative_velocity=(1.0, 0.0, 0.0))
    rec = HistoryRecorder(capacity=16)
    rpm = plant.hover_rpm()
    for k in range(40):                                # grows past the initial capacity
        plant.step(0.01, rpm)
        extra = {"rpm_cmd_{i}": rpm, "ref_x_m": 0.1 * k}
        if k >= 10:
            extra["late_value_N"] = 2.0                # first seen at row 10: back-filled with NaN
        rec.record(plant.time_s, plant, extra)
    cols = rec.columns()
    assert list(cols)[:len(plant_column_names(1))] == plant_column_names(1)
    assert list(cols)[-6:] == ["rpm_cmd_0", "rpm_cmd_1", "rpm_cmd_2", "rpm_cmd_3", "ref_x_m", "late_value_N"]
    assert len(rec) == 40 and all(len(c) == 40 for c in cols.values())
    s = plant.state
    np.testing.assert_allclose([cols["quad_z_m"][-1], cols["payload_vx_m_s"][-1], cols["payload_qw"][-1]],
                               [s.quad_position[2], s.payload_velocity[0], s.payload_quaternion[0]])
    assert cols["quad_r_rad_s"][-1] == s.quad_body_rate[2]
    assert cols["cable_tension_N"][-1] == plant.cable_tensions()[0]
    assert cols["swing_angle_deg"][-1] == plant.swing_angle_deg()
    np.testing.assert_allclose([cols[f"motor_thrust_{i}_N"][-1] for i in range(4)], plant.motor_thrusts_N())
    np.testing.assert_allclose([cols[f"motor_rpm_{i}"][-1] for i in range(4)], plant.motor_rpm())
    assert np.all(np.isnan(cols["late_value_N"][:10])) and np.all(cols["late_value_N"][10:] == 2.0)
    back = read_history_csv(rec.write(tmp_path / "run.csv"))
    assert list(back) == list(cols)
    np.testing.assert_array_equal(back["payload_x_m"], cols["payload_x_m"])


def test_more_cables_get_numbered_tension_columns():
    """Cable 1 is cable_tension_N (the thesis's single cable); further cables are cable_2_tension_N, ..."""
    v = VehicleParams.from_toml()
    v = v.replace(cables=v.cables + (CableParams(1.0, 6283.2, 300.0, (0.0, 0.05, 0.15), (0.0, 0.05, -0.05)),))
    plant = Plant(v)
    rec = HistoryRecorder()
    rec.record(0.0, plant)
    cols = rec.columns()
    assert "cable_tension_N" in cols and "cable_2_tension_N" in cols
    np.testing.assert_allclose([cols["cable_tension_N"][0], cols["cable_2_tension_N"][0]], plant.cable_tensions())
