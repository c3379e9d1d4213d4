"""companion.control.interface.Measurement: the controller's input as one frozen value (NED, SI).

Built from the companion's telemetry snapshot (``Telemetry.measurement``) and the simulator's plant
state (``PlantState.measurement``); a controller given it or the equivalent mapping computes the same
command (the contract of docs/architecture.md, "Measurement (controller input)"), and a missing or
non-finite value makes it hold its last safe command.
"""
import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.control.factory import CONTROLLERS, make_controller
from companion.control.interface import Measurement, Reference
from companion.mavlink.link import Telemetry, VehicleLink
from companion.params import VehicleParams

VEH = VehicleParams.from_toml()


def _values():
    return dict(quad_position=np.array([0.1, -0.2, -10.0]), quad_velocity=np.array([0.5, 0.0, -0.1]),
                quad_quaternion=np.array([0.999, 0.02, -0.01, 0.03]), quad_body_rate=np.array([0.01, 0.02, -0.03]),
                payload_position=np.array([0.15, -0.18, -8.95]), payload_velocity=np.array([0.45, 0.02, -0.1]))


def test_fields_are_the_documented_six_and_the_value_is_frozen():
    assert Measurement.FIELDS == ("quad_position", "quad_velocity", "quad_quaternion", "quad_body_rate",
                                  "payload_position", "payload_velocity")
    assert tuple(f.name for f in dataclasses.fields(Measurement)) == Measurement.FIELDS
    m = Measurement(**_values())
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.quad_position = np.zeros(3)


def test_of_takes_a_measurement_a_mapping_or_an_object_with_the_fields():
    v = _values()
    m = Measurement(**v)
    assert Measurement.of(m) is m
    partial = Measurement.of({"quad_position": v["quad_position"]})
    assert partial.quad_position is v["quad_position"] and partial.payload_velocity is None
    assert all(getattr(Measurement.of(None), k) is None for k in Measurement.FIELDS)
    obj = type("State", (), v)()
    assert all(getattr(Measurement.of(obj), k) is v[k] for k in Measurement.FIELDS)
    # a value type, not a mapping: fields by name only (the dict access it once kept is gone)
    with pytest.raises(TypeError):
        m["payload_position"]
    moved = m.with_payload(np.zeros(3), np.ones(3))
    assert moved.quad_position is m.quad_position and np.array_equal(moved.payload_velocity, np.ones(3))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_controller_computes_the_same_command_from_the_value_and_from_its_mapping(name):
    ref = Reference.hold(np.array([0.0, 0.0, -10.0]))
    a, b = make_controller(name, VEH), make_controller(name, VEH)
    v = _values()
    for k in range(3):
        t = 0.01 * k
        oa = a.update(t, Measurement(**v), ref)
        ob = b.update(t, dict(v), ref)
        assert not oa.held
        assert np.array_equal(oa.rpm, ob.rpm) and np.array_equal(oa.q_des, ob.q_des)


@pytest.mark.parametrize("name", ["B", "C", "D"])
def test_a_missing_payload_holds_the_last_command(name):
    c = make_controller(name, VEH)
    ref = Reference.hold(np.array([0.0, 0.0, -10.0]))
    good = c.update(0.0, Measurement(**_values()), ref)
    dropout = Measurement(**_values()).with_payload(None, None)
    out = c.update(0.01, dropout, ref)
    assert out.held and np.array_equal(out.rpm, good.rpm)


def test_telemetry_measurement_is_the_received_state_with_the_payload_given():
    """LOCAL_POSITION_NED and ATTITUDE_QUATERNION (PX4's NED and FRD) become the measurement's quadrotor state."""
    enc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    class _Link:
        mav = enc

    vl = VehicleLink(_Link())
    vl.handle(enc.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0))
    vl.handle(enc.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.5, -0.5, 0.1))
    vl.handle(enc.attitude_quaternion_encode(1000, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3))
    tel = vl.telemetry
    assert isinstance(tel, Telemetry) and tel.valid
    pay_p, pay_v = np.array([1.0, 2.0, -2.0]), np.zeros(3)
    m = tel.measurement(pay_p, pay_v)
    assert isinstance(m, Measurement)
    np.testing.assert_allclose(m.quad_position, [1.0, 2.0, -3.0])
    np.testing.assert_allclose(m.quad_velocity, [0.5, -0.5, 0.1], atol=1e-7)
    np.testing.assert_allclose(m.quad_quaternion, [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(m.quad_body_rate, [0.1, 0.2, 0.3], atol=1e-7)
    assert m.payload_position is pay_p and m.payload_velocity is pay_v
    assert tel.measurement().payload_position is None


def test_plant_state_measurement_is_the_true_state():
    from sim_bridge.plant.dynamics import Plant

    plant = Plant(VEH)
    plant.reset(quad_position=(1.0, -2.0, -3.0))
    s = plant.state
    m = s.measurement()
    assert all(getattr(m, k) is getattr(s, k) for k in Measurement.FIELDS)
