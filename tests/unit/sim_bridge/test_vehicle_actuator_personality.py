"""serve's PX4 v1.13 personalities of SET_ACTUATOR_CONTROL_TARGET (PX4 v1.13's mixer input).

"mixer": group 0 is PX4 v1.13's mixer input (roll, pitch, yaw, thrust), mixed as PX4's multirotor
mixer (``output_mapping.px4_mix``); "refuse": a lockstep build drops it with PX4's text; "motors"
(default): per-motor controls, as through a passthrough mixer.
"""
import asyncio
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import output_mapping as om
from companion.mavlink.transport import open_link
from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import LOCKSTEP_REFUSAL, decode_actuator_mixer_input
from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

V = VehicleParams.from_toml()
_mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)


def _msg(controls):
    return _mav.set_actuator_control_target_encode(0, 0, 1, 1, list(controls))


@pytest.mark.parametrize("mixer", ["quad_w", "quad_x"])
def test_mixer_input_round_trips_the_companions_motor_speeds(mixer):
    """The controls fly's --output actuator computes for four motor speeds come back as those speeds."""
    mix = om.px4_mix(mixer)
    rpm = np.array([5200.0, 5600.0, 5400.0, 5000.0])
    controls = om.rpm_to_mixer_controls(rpm, V, mix)
    got = decode_actuator_mixer_input(_msg(controls), V, mix).rpm
    np.testing.assert_allclose(got, rpm, rtol=2e-3)


def test_roll_input_speeds_up_the_motors_on_the_left():
    """A positive roll torque (right wing down, FRD) raises the motors with y < 0 and lowers the others."""
    mix = om.px4_mix("quad_x")
    base = decode_actuator_mixer_input(_msg([0, 0, 0, 0.5, 0, 0, 0, 0]), V, mix).rpm
    roll = decode_actuator_mixer_input(_msg([0.2, 0, 0, 0.5, 0, 0, 0, 0]), V, mix).rpm
    positions = np.array(om.PX4_GEOMETRIES["quad_x"][0])
    left = positions[:, 1] < 0
    assert np.all(roll[left] > base[left]) and np.all(roll[~left] < base[~left])


def test_lockstep_personality_refuses_with_px4s_text():
    async def main():
        client = await open_link("udpin://127.0.0.1:0", source_system=255, source_component=190)
        v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{client.local_address[1]}",),
                                            lockstep=True, start="air", actuator_input="refuse"))
        await v.start()
        await v.advance(0.05)
        for _ in range(30):
            client.send(client.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.0] * 8))
            await v.advance(0.05)
        texts = [t for _, _, t in v.statustexts]
        assert v.autopilot.setpoint is None and v.counters.setpoints_rejected == 30
        assert texts.count(LOCKSTEP_REFUSAL) == 2          # once a second (1.5 s of messages)
        await v.stop()
        client.close()
    asyncio.run(main())


def test_bad_personality_is_refused():
    with pytest.raises(ValueError):
        VehicleConfig(actuator_input="pwm")
    assert math.isfinite(VehicleConfig().ready_delay_s)
