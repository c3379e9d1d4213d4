"""sim_bridge.vehicle.vehicle over real loopback UDP in lockstep: the PX4-like MAVLink contract.

Each test runs the vehicle on a virtual clock (``VehicleConfig(lockstep=True)``)
and talks to it with slungload's own transport, as a companion computer would.
Claims checked: PX4 identity and custom-mode encoding (px4_custom_mode.h),
COMMAND_ACK addressing (MAVLink command protocol), PX4's offboard rules
(stream >= 2 Hz before entry, COM_OF_LOSS_T failsafe), the parameter protocol,
LAND until the payload reaches the ground, the camera channel of thesis sec. 5.3
(LANDING_TARGET angles = atan of the Pixy's tan values), and that malformed or
non-finite input never reaches the plant.
"""
import asyncio
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import output_mapping, px4_modes
from companion.mavlink.transport import open_link
from sim_bridge.vehicle import telemetry
from sim_bridge.camera.angles import CameraModel
from sim_bridge.vehicle.vehicle import PAYLOAD_POSITION_NAME, PAYLOAD_VELOCITY_NAME, SimVehicle, VehicleConfig

KEY = bytes.fromhex("42" * 32)
POS_ONLY = 0b0000_1101_1111_1000          # ignore velocity, acceleration, yaw rate (bits 3-8, 11)


async def _setup(signing_key=None, client_key="same", **cfg):
    ck = signing_key if client_key == "same" else client_key
    client = await open_link("udpin://127.0.0.1:0", source_system=255, source_component=190, signing_key=ck)
    port = client.local_address[1]
    cfg.setdefault("start", "air")      # these tests fly from an airborne hover (serve's default boots on the ground)
    v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), lockstep=True,
                                        signing_key=signing_key, **cfg))
    await v.start()
    await v.advance(0.05)
    return v, client


def _drain(client):
    out = []
    while (m := client.recv_nowait()) is not None:
        out.append(m)
    return out


def _of(msgs, name):
    return [m for m in msgs if m.get_type() == name]


def _cmd(client, command, *params, target_system=1, target_component=1):
    p = list(params) + [0.0] * (7 - len(params))
    return client.mav.command_long_encode(target_system, target_component, command, 0, *p)


def _pos_sp(client, x, y, z, mask=POS_ONLY, frame=mavlink2.MAV_FRAME_LOCAL_NED, target_system=1):
    return client.mav.set_position_target_local_ned_encode(0, target_system, 1, frame, mask, x, y, z,
                                                            0, 0, 0, 0, 0, 0, 0.0, 0.0)


async def _stream(v, client, make, seconds, rate_hz=20.0):
    n = int(round(seconds * rate_hz))
    for _ in range(n):
        client.send(make(), allow_nonfinite=True)
        await v.advance(1.0 / rate_hz)


def _run(coro):
    return asyncio.run(coro)


def test_identity_heartbeat_and_health():
    """HEARTBEAT: quadrotor, PX4, CUSTOM_MODE_ENABLED|SAFETY_ARMED, HOLD = AUTO.LOITER; SYS_STATUS has the pre-arm bit."""
    async def main():
        v, c = await _setup()
        await v.advance(1.2)
        msgs = _drain(c)
        hb = _of(msgs, "HEARTBEAT")
        assert len(hb) >= 1
        h = hb[-1]
        assert (h.get_srcSystem(), h.get_srcComponent()) == (1, 1)
        assert h.type == mavlink2.MAV_TYPE_QUADROTOR and h.autopilot == mavlink2.MAV_AUTOPILOT_PX4
        assert h.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert h.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert px4_modes.decode_custom_mode(h.custom_mode) == (4, 3)
        ss = _of(msgs, "SYS_STATUS")[-1]
        assert ss.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
        assert ss.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
        lp = _of(msgs, "LOCAL_POSITION_NED")[-1]
        assert lp.z == pytest.approx(-10.0, abs=0.02)     # starts holding 10 m
        # default rate of LOCAL_POSITION_NED: 30 Hz over 1.2 s of vehicle time
        assert 30 <= len(_of(msgs, "LOCAL_POSITION_NED")) <= 40
        ext = _of(msgs, "EXTENDED_SYS_STATE")[-1]
        assert ext.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR
        await v.stop(); c.close()
    _run(main())


def test_commands_are_acked_to_sender_and_foreign_targets_ignored():
    """COMMAND_ACK goes back to the sender's system/component; unsupported -> UNSUPPORTED; other targets ignored."""
    async def main():
        v, c = await _setup()
        c.send(_cmd(c, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_ROI_LOCATION, 1.0))                  # unsupported
        c.send(_cmd(c, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, target_system=7))  # not us
        c.send(_cmd(c, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))                  # in air: denied
        c.send(_cmd(c, mavlink2.MAV_CMD_REQUEST_MESSAGE, float(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)))
        c.send(_cmd(c, mavlink2.MAV_CMD_REQUEST_MESSAGE, float(mavlink2.MAVLINK_MSG_ID_HOME_POSITION)))
        await v.advance(0.05)
        msgs = _drain(c)
        acks = _of(msgs, "COMMAND_ACK")
        assert [(a.command, a.result) for a in acks] == [
            (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_RESULT_ACCEPTED),
            (mavlink2.MAV_CMD_DO_SET_ROI_LOCATION, mavlink2.MAV_RESULT_UNSUPPORTED),
            (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_RESULT_DENIED),
            (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_RESULT_ACCEPTED),
            (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_RESULT_ACCEPTED)]
        assert all((a.target_system, a.target_component) == (255, 190) for a in acks)
        assert v.counters.ignored_other_target == 1
        av = _of(msgs, "AUTOPILOT_VERSION")[0]
        assert av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert av.flight_sw_version >> 24 == 1
        assert len(_of(msgs, "HOME_POSITION")) >= 1
        assert v.autopilot.armed
        await v.stop(); c.close()
    _run(main())


def test_set_message_interval_changes_the_rate():
    """MAV_CMD_SET_MESSAGE_INTERVAL: 100 ms -> 10 Hz; -1 disables; unknown ids are UNSUPPORTED."""
    async def main():
        v, c = await _setup()
        c.send(_cmd(c, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink2.MAVLINK_MSG_ID_ATTITUDE), 100000.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink2.MAVLINK_MSG_ID_ODOMETRY), -1.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 60000.0, 1000.0))
        await v.advance(0.02)
        acks = _of(_drain(c), "COMMAND_ACK")
        assert [a.result for a in acks] == [0, 0, mavlink2.MAV_RESULT_UNSUPPORTED]
        await v.advance(2.0)
        msgs = _drain(c)
        assert 19 <= len(_of(msgs, "ATTITUDE")) <= 21
        assert _of(msgs, "ODOMETRY") == []
        await v.stop(); c.close()
    _run(main())


def test_offboard_without_a_stream_is_accepted_and_fails_safe_like_px4():
    """PX4 (measured on the binary): DO_SET_MODE OFFBOARD without a setpoint stream is ACCEPTED; armed in
    the air, COM_OF_LOSS_T later the failsafe acts (COM_OBL_RC_ACT 0: POSCTL, "Failsafe activated"); a
    stream that starts returns the vehicle to OFFBOARD; when it stops, COM_OF_LOSS_T after the last
    setpoint POSCTL again, and it resumes OFFBOARD with the stream."""
    async def main():
        v, c = await _setup()
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await v.advance(0.05)
        assert _of(_drain(c), "COMMAND_ACK")[-1].result == mavlink2.MAV_RESULT_ACCEPTED
        assert v.autopilot.mode == "OFFBOARD"
        loss = v.params["COM_OF_LOSS_T"]
        assert await v.run_until(lambda s: s.autopilot.mode != "OFFBOARD", loss + 0.5)
        assert v.autopilot.mode == "POSCTL"
        await v.advance(0.05)
        msgs = _drain(c)
        assert "Failsafe activated" in [m.text for m in _of(msgs, "STATUSTEXT")]
        assert px4_modes.decode_custom_mode(_of(msgs, "HEARTBEAT")[-1].custom_mode) == (3, 0)
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.3)
        assert v.autopilot.mode == "OFFBOARD"
        t_last = v.time_s
        ok = await v.run_until(lambda s: s.autopilot.mode != "OFFBOARD", loss + 0.5)
        assert ok and v.autopilot.mode == "POSCTL"
        assert loss - 0.06 <= v.time_s - t_last <= loss + 0.06
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.3)
        assert v.autopilot.mode == "OFFBOARD"
        # a mode the user chooses ends the return to OFFBOARD
        await v.run_until(lambda s: s.autopilot.mode != "OFFBOARD", loss + 0.5)
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0))
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.3)
        assert v.autopilot.mode == "HOLD"
        await v.stop(); c.close()
    _run(main())


def test_params_list_read_set_and_land_failsafe():
    """PARAM_REQUEST_LIST/READ/SET (INT32 bytewise as PX4); COM_OBL_RC_ACT=4 makes the failsafe LAND."""
    async def main():
        v, c = await _setup()
        c.send(c.mav.param_request_list_encode(1, 1))
        await v.advance(1.0)                               # the list is paced (848 parameters)
        pv = _of(_drain(c), "PARAM_VALUE")
        names = [p.param_id for p in pv]
        assert "COM_OF_LOSS_T" in names and len(pv) == pv[0].param_count
        assert [p.param_index for p in pv] == list(range(len(pv)))
        lt = next(p for p in pv if p.param_id == "COM_OF_LOSS_T")
        assert lt.param_value == pytest.approx(1.0) and lt.param_type == mavlink2.MAV_PARAM_TYPE_REAL32
        import struct
        wire = struct.unpack("<f", struct.pack("<i", 4))[0]
        c.send(c.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", wire, mavlink2.MAV_PARAM_TYPE_INT32))
        c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, mavlink2.MAV_PARAM_TYPE_REAL32))
        c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", float("inf"), mavlink2.MAV_PARAM_TYPE_REAL32),
               allow_nonfinite=True)                       # refused: value stays 0.5
        await v.advance(0.02)
        echoes = _of(_drain(c), "PARAM_VALUE")
        assert [e.param_id for e in echoes] == ["COM_OBL_RC_ACT", "COM_OF_LOSS_T", "COM_OF_LOSS_T"]
        assert struct.unpack("<i", struct.pack("<f", echoes[0].param_value))[0] == 4
        assert echoes[2].param_value == pytest.approx(0.5)
        assert v.params["COM_OBL_RC_ACT"] == 4 and v.params["COM_OF_LOSS_T"] == 0.5
        c.send(c.mav.param_request_read_encode(1, 1, b"MPC_LAND_SPEED", -1))
        await v.advance(0.02)
        assert _of(_drain(c), "PARAM_VALUE")[0].param_value == pytest.approx(0.7)
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.5)
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.2)
        assert v.autopilot.mode == "OFFBOARD"
        assert await v.run_until(lambda s: s.autopilot.mode != "OFFBOARD", 1.0)
        assert v.autopilot.mode == "LAND"
        await v.stop(); c.close()
    _run(main())


def test_land_until_payload_touches_ground_then_disarm():
    """NAV_LAND descends at MPC_LAND_SPEED (0.7 m/s) below MPC_LAND_ALT2; the payload is set down first, then
    the vehicle; PX4's land detector declares the landing and COM_DISARM_LAND (2 s) later it disarms.
    Both bodies then rest on the ground (contact physics, no freezing)."""
    async def main():
        v, c = await _setup(altitude_m=4.0)
        c.send(_cmd(c, mavlink2.MAV_CMD_NAV_LAND))
        await v.advance(2.0)
        z0 = v.plant.state.quad_position[2]
        await v.advance(1.0)
        assert v.plant.state.quad_velocity[2] == pytest.approx(0.7, abs=0.05)
        assert v.plant.state.quad_position[2] - z0 == pytest.approx(0.7, abs=0.05)
        assert await v.run_until(lambda s: s.autopilot.landed, 15.0)
        foot, bottom = v.plant.ground_clearance_m()
        assert abs(foot) < 0.002 and abs(bottom) < 0.002          # both on the ground, within millimetres
        t_landed = v.time_s
        assert await v.run_until(lambda s: not s.autopilot.armed, 3.0)
        assert v.time_s - t_landed == pytest.approx(v.params["COM_DISARM_LAND"], abs=0.02)
        await v.advance(0.5)
        msgs = _drain(c)
        assert _of(msgs, "EXTENDED_SYS_STATE")[-1].landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
        assert not _of(msgs, "HEARTBEAT")[-1].base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        z_landed = v.plant.state.quad_position[2]
        await v.advance(0.5)
        assert v.plant.state.quad_position[2] == pytest.approx(z_landed, abs=1e-4)   # at rest on its gear
        await v.stop(); c.close()
    _run(main())


def test_position_step_in_offboard_arrives():
    """A 3 m north step via SET_POSITION_TARGET_LOCAL_NED: the Controller-A position loop arrives within 0.2 m."""
    async def main():
        v, c = await _setup()
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.5)
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await _stream(v, c, lambda: _pos_sp(c, 3, 0, -10), 10.0)
        r = v.plant.state.quad_position
        assert abs(r[0] - 3.0) < 0.2 and abs(r[1]) < 0.2 and abs(r[2] + 10.0) < 0.2
        await v.stop(); c.close()
    _run(main())


def test_malformed_bytes_and_nonfinite_setpoints_never_reach_the_plant():
    """Garbage, truncated, wrong-CRC frames and NaN/inf setpoints: counted, rejected, the state stays finite."""
    async def main():
        v, c = await _setup()
        rng = np.random.default_rng(7)
        good = _pos_sp(c, 1, 0, -10).pack(c.mav)
        bad_crc = bytearray(good); bad_crc[-2] ^= 0x5A
        for _ in range(20):
            c.send_raw(rng.integers(0, 256, int(rng.integers(1, 300))).astype(np.uint8).tobytes())
        c.send_raw(good[: len(good) // 2])
        c.send_raw(bytes(bad_crc))
        c.send_raw(b"\xfd" * 50)
        nan_sp = c.mav.set_position_target_local_ned_encode(0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                            float("nan"), 0.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0)
        inf_att = c.mav.set_attitude_target_encode(0, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, float("inf"))
        nan_act = c.mav.set_actuator_control_target_encode(0, 0, 1, 1, [float("nan")] + [0.0] * 7)
        body = _pos_sp(c, 1, 0, -10, frame=mavlink2.MAV_FRAME_BODY_NED)
        for m in (nan_sp, inf_att, nan_act, body):
            c.send(m, allow_nonfinite=True)
        await v.advance(0.5)
        stats = v.links[0].stats
        assert stats.bad_crc >= 1 and stats.parse_errors >= 1
        # PX4's receiver: a NaN in a used field is "not controlled" (the setpoint is taken and held as
        # invalid, "stop and wait"), BODY_NED is flown; inf thrust and a NaN actuator control are refused
        assert v.counters.setpoints_rejected == 2
        assert v.counters.handler_errors == 0
        assert v.state_is_finite()
        # the vehicle still works: a valid stream is accepted afterwards
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.5)
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.2)
        assert v.autopilot.mode == "OFFBOARD" and v.state_is_finite()
        await v.stop(); c.close()
    _run(main())


def test_signing_drops_unsigned_setpoints_and_obeys_signed_ones():
    """MAVLink 2 signing on: an unsigned SET_POSITION_TARGET_LOCAL_NED stream is dropped; a signed one is flown."""
    async def main():
        v, signed = await _setup(signing_key=KEY)
        vehicle_port = v.links[0].local_address[1]
        unsigned = await open_link(f"udpout://127.0.0.1:{vehicle_port}", source_system=254, source_component=190)
        await _stream(v, unsigned, lambda: _pos_sp(unsigned, 2, 0, -10), 1.0)
        assert v.autopilot.setpoint is None
        assert v.links[0].stats.dropped_unsigned >= 20
        unsigned.send(_cmd(unsigned, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await v.advance(0.05)
        assert v.autopilot.mode == "HOLD" and v.counters.commands == 0
        await _stream(v, signed, lambda: _pos_sp(signed, 2, 0, -10), 0.5)
        signed.send(_cmd(signed, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await _stream(v, signed, lambda: _pos_sp(signed, 2, 0, -10), 6.0)
        assert v.autopilot.mode == "OFFBOARD"
        assert abs(v.plant.state.quad_position[0] - 2.0) < 0.2
        # everything the vehicle sent was signed
        assert all(m.get_signed() for m in _drain(signed))
        unsigned.close()
        await v.stop(); signed.close()
    _run(main())


def test_attitude_and_actuator_setpoints_hold_hover():
    """SET_ATTITUDE_TARGET level + hover thrust, and SET_ACTUATOR_CONTROL_TARGET at hover RPM, keep altitude for 1 s."""
    async def main():
        v, c = await _setup()
        hover = output_mapping.hover_thrust_normalized(v.vehicle)
        att = lambda: c.mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, hover)  # noqa: E731
        await _stream(v, c, att, 0.5)
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        await _stream(v, c, att, 1.0)
        assert v.autopilot.mode == "OFFBOARD" and v.autopilot.last_output["path"] == "attitude"
        s = v.plant.state
        assert abs(s.quad_velocity[2]) < 0.3 and np.linalg.norm(s.quad_body_rate) < 0.2
        controls = output_mapping.rpm_to_actuator_controls(v.plant.hover_rpm(), v.vehicle)
        act = lambda: c.mav.set_actuator_control_target_encode(0, 0, 1, 1, controls)  # noqa: E731
        await _stream(v, c, act, 1.0)
        assert v.autopilot.last_output["path"] == "actuator"
        assert np.allclose(v.plant.commanded_rpm(), v.plant.hover_rpm(), rtol=1e-6)
        assert abs(v.plant.state.quad_velocity[2]) < 0.3
        await v.stop(); c.close()
    _run(main())


def test_camera_landing_target_and_truth_channel():
    """LANDING_TARGET angle = atan(tan theta) of the camera model (sec. 5.3); DEBUG_VECT carries the true payload state."""
    async def main():
        v, c = await _setup(payload_relative_velocity_m_s=(1.0, 0.5, 0.0))
        await v.advance(0.3)
        msgs = _drain(c)
        lts = _of(msgs, "LANDING_TARGET")
        assert 16 <= len(lts) <= 19                                # 50 Hz over 0.35 s
        assert all(lt.frame == mavlink2.MAV_FRAME_BODY_FRD for lt in lts)
        state = v.plant.state
        tx, ty = CameraModel(v.vehicle, field_of_view_deg=None).measure(state)
        last = lts[-1]
        assert last.time_usec == pytest.approx(v.time_s * 1e6, abs=25000)
        assert math.tan(last.angle_x) == pytest.approx(tx, abs=0.05)
        assert math.tan(last.angle_y) == pytest.approx(ty, abs=0.05)
        assert abs(last.angle_x) > 0.05                            # the payload swings
        dv = _of(msgs, "DEBUG_VECT")
        p = [d for d in dv if d.name == PAYLOAD_POSITION_NAME][-1]
        vv = [d for d in dv if d.name == PAYLOAD_VELOCITY_NAME][-1]
        assert p.z == pytest.approx(state.payload_position[2], abs=0.05)
        assert np.linalg.norm([vv.x, vv.y, vv.z]) > 0.1
        await v.stop(); c.close()
    _run(main())


def test_rearm_and_takeoff_after_landing():
    """After LAND: arm, NAV_TAKEOFF (param7 AMSL, as PX4) climbs at MPC_TKO_SPEED and holds the takeoff altitude."""
    async def main():
        v, c = await _setup(altitude_m=2.0)
        c.send(_cmd(c, mavlink2.MAV_CMD_NAV_LAND))
        assert await v.run_until(lambda s: s.autopilot.landed and not s.autopilot.armed, 15.0)
        _drain(c)
        c.send(_cmd(c, mavlink2.MAV_CMD_NAV_TAKEOFF))               # param7 0 m AMSL: below home, denied
        c.send(_cmd(c, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                    v.config.home[2] + 3.0), allow_nonfinite=True)   # NaN = "unset", as MAVSDK sends
        await v.advance(0.05)
        acks = [(a.command, a.result) for a in _of(_drain(c), "COMMAND_ACK")]
        assert acks == [(mavlink2.MAV_CMD_NAV_TAKEOFF, mavlink2.MAV_RESULT_DENIED),
                        (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_RESULT_ACCEPTED),
                        (mavlink2.MAV_CMD_NAV_TAKEOFF, mavlink2.MAV_RESULT_ACCEPTED)]
        assert v.autopilot.mode == "TAKEOFF"
        assert await v.run_until(lambda s: not s.autopilot.landed, 1.5)     # after PX4's 1 s spool-up
        assert await v.run_until(lambda s: s.autopilot.mode == "HOLD", 12.0)
        await v.advance(3.0)
        assert v.plant.state.quad_position[2] == pytest.approx(-3.0, abs=0.15)
        assert v.state_is_finite()
        await v.stop(); c.close()
    _run(main())


def test_fuzzed_fields_never_break_the_vehicle():
    """Seeded fuzz: well-framed messages with random/NaN/inf/huge fields never raise in a handler or reach the plant."""
    async def main():
        v, c = await _setup()
        rng = np.random.default_rng(11)
        specials = [math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, 1.0, -1.0]
        cmds = [400, 176, 22, 21, 511, 510, 512, 520, 410, 519, 12345]

        def f():
            return float(rng.choice(specials)) if rng.random() < 0.5 else float(rng.normal(0, 100))

        def make():
            k = int(rng.integers(0, 8))
            ts = int(rng.choice([0, 1, 1, 1, 2]))
            if k == 0:
                return c.mav.command_long_encode(ts, 1, int(rng.choice(cmds)), 0, *[f() for _ in range(7)])
            if k == 1:
                return c.mav.command_int_encode(ts, 1, int(rng.integers(0, 20)), int(rng.choice(cmds)), 0, 0,
                                                f(), f(), f(), f(), int(rng.integers(-2**31, 2**31)),
                                                int(rng.integers(-2**31, 2**31)), f())
            if k == 2:
                return c.mav.set_position_target_local_ned_encode(0, ts, 1, int(rng.integers(0, 22)),
                                                                  int(rng.integers(0, 65536)),
                                                                  *[f() for _ in range(11)])
            if k == 3:
                return c.mav.set_attitude_target_encode(0, ts, 1, int(rng.integers(0, 256)),
                                                        [f() for _ in range(4)], f(), f(), f(), f())
            if k == 4:
                return c.mav.set_actuator_control_target_encode(0, int(rng.integers(0, 4)), ts, 1,
                                                                [f() for _ in range(8)])
            if k == 5:
                name = rng.choice([b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"SLG_CAM_RATE", b"NOPE"])
                return c.mav.param_set_encode(ts, 1, name, f(), int(rng.integers(0, 11)))
            if k == 6:
                return c.mav.param_request_read_encode(ts, 1, b"SLG_CAM_NOISE", int(rng.integers(-5, 20)))
            return c.mav.mission_request_list_encode(ts, 1, int(rng.integers(0, 3)))

        for _ in range(40):
            for _ in range(10):
                c.send(make(), allow_nonfinite=True)
            await v.advance(0.05)
        await v.advance(0.5)
        assert v.counters.handler_errors == 0, v.last_error
        assert v.counters.tick_errors == 0 and v.counters.telemetry_errors == 0, v.last_error
        assert v.state_is_finite()
        assert all(math.isfinite(x) for x in v.params.values.values())
        await v.stop(); c.close()
    _run(main())


def test_landing_target_feeds_the_eq_5_1_to_5_10_estimator():
    """LANDING_TARGET angles, decoded with tan() and solved by eqs. (5.1)-(5.10), give the true payload position."""
    from companion.estimation.camera import CameraPayloadEstimator

    async def main():
        v, c = await _setup(payload_relative_velocity_m_s=(1.5, -0.8, 0.0))
        est = CameraPayloadEstimator(v.vehicle)
        errors, states, lts, truths = [], {}, {}, {}
        for _ in range(60):
            await v.advance(0.01)
            states[int(v.time_s * 1e6)] = v.plant.state
            for m in _drain(c):
                if m.get_type() == "LANDING_TARGET":
                    lts[m.time_usec] = m
                elif m.get_type() == "DEBUG_VECT" and m.name == PAYLOAD_POSITION_NAME:
                    truths[m.time_usec] = m
        for tu in sorted(set(lts) & set(truths) & set(states)):
            s, lt, truth = states[tu], lts[tu], truths[tu]
            rp, _ = est.update(tu * 1e-6, math.tan(lt.angle_x), math.tan(lt.angle_y), s.quad_position,
                               s.quad_velocity, s.quad_quaternion, s.quad_body_rate)
            errors.append(np.linalg.norm(rp - [truth.x, truth.y, truth.z]))
        assert len(errors) >= 20
        print(f'camera estimate error: max {max(errors)*1000:.1f} mm over {len(errors)} frames')
        assert max(errors) < 0.005             # float32 angles; taut cable (stretch < 1 mm), sec. 5.3
        assert v.plant.swing_angle_deg() > 5.0
        await v.stop(); c.close()
    _run(main())


def test_scenario_start_on_offboard_is_algorithm_3_at_a_camera_frame():
    """VehicleConfig(initial_state_on_offboard=True): the vehicle boots hovering at rest; once OFFBOARD is
    accepted, after the physics step of the first tick ending on a camera frame instant (k / SLG_CAM_RATE),
    the plant is re-initialised by Algorithm 3 (eq. (3.49) settled payload offset below the quadrotor,
    v^q = thesis Sim 2's [6, 0, 0], v^p = v^q + the relative disturbance) at the current position; the
    first telemetry after it carries exactly that state and ``scenario_start_t_s`` is its time stamp."""
    async def main():
        v, c = await _setup(initial_state_on_offboard=True, quad_velocity_m_s=(6.0, 0.0, 0.0),
                            payload_relative_velocity_m_s=(0.0, 1.0, 0.0), camera_rate_hz=25.0,
                            rates_hz={"ODOMETRY": 100.0})
        assert np.linalg.norm(v.plant.state.quad_velocity) < 1e-3 and v.scenario_start_t_s is None   # hovering
        await _stream(v, c, lambda: _pos_sp(c, 0, 0, -10), 0.5)
        assert v.scenario_start_t_s is None                 # not before OFFBOARD
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MODE, 1.0, 6.0))
        c.send(_pos_sp(c, 0, 0, -10))
        await asyncio.sleep(0.01)
        _drain(c)
        r_before = None
        while v.scenario_start_t_s is None:
            r_before = np.array(v.plant.state.quad_position)
            await v.advance(v.dt)
            assert v.time_s < 1.0
        t0 = v.scenario_start_t_s
        assert t0 == v.time_s and abs(t0 * 25.0 - round(t0 * 25.0)) < 1e-9     # on the 25 Hz camera grid
        s = v.plant.state
        d, _ = v.plant.settled_offset()
        np.testing.assert_allclose(s.quad_velocity, [6.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(s.payload_velocity, [6.0, 1.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(np.asarray(s.payload_position) - s.quad_position, d, atol=1e-12)
        assert np.linalg.norm(np.asarray(s.quad_position) - r_before) < 0.01   # where it was
        await asyncio.sleep(0.01)
        odo = [m for m in _of(_drain(c), "ODOMETRY") if m.time_usec == int(round(t0 * 1e6))]
        assert odo and abs(odo[0].x - s.quad_position[0]) < 1e-4
        v_ned = np.asarray(v.plant.state.quad_velocity)
        assert abs(odo[0].vx - 6.0) < 1e-5 and np.allclose(v_ned, [6, 0, 0])     # level: body FRD = NED
        await v.stop(); c.close()
    _run(main())


def test_time_stamps_are_rounded_not_truncated():
    """Vehicle time 2.01 s is stamped 2010 ms / 2010000 us (``int(2.01 * 1e6)`` would give 2009999):
    every state message's stamp is the tick time rounded to its resolution."""
    async def main():
        v, c = await _setup()
        await v.advance(2.01 - v.time_s)
        assert v.time_s == pytest.approx(2.01, abs=1e-12)
        assert telemetry.boot_us(v) == 2_010_000 and telemetry.boot_ms(v) == 2010
        await v.advance(0.5)
        msgs = _drain(c)
        for name, field, scale in (("ODOMETRY", "time_usec", 1e6), ("HIGHRES_IMU", "time_usec", 1e6),
                                   ("LOCAL_POSITION_NED", "time_boot_ms", 1e3), ("ATTITUDE", "time_boot_ms", 1e3)):
            stamps = np.array([getattr(m, field) for m in _of(msgs, name)], dtype=float) / scale
            assert len(stamps) >= 5, name
            ticks = stamps * 100.0                       # 100 Hz tick grid
            assert np.all(np.abs(ticks - np.round(ticks)) < 1e-9), (name, stamps[:5])
        await v.stop(); c.close()
    _run(main())


# ------------------------------------------------------------------ services (issue: PX4's services)
def test_autopilot_version_reports_px4s_capabilities():
    """AUTOPILOT_VERSION has PX4's bits (mavlink_main.cpp) that clients check: MISSION_INT, fences, rally, ..."""
    async def main():
        v, c = await _setup()
        c.send(_cmd(c, mavlink2.MAV_CMD_REQUEST_MESSAGE, float(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)))
        await v.advance(0.05)
        caps = _of(_drain(c), "AUTOPILOT_VERSION")[0].capabilities
        for bit in ("MISSION_INT", "MISSION_FLOAT", "MISSION_FENCE", "MISSION_RALLY", "COMMAND_INT", "PARAM_FLOAT",
                    "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "MAVLINK2"):
            assert caps & getattr(mavlink2, "MAV_PROTOCOL_CAPABILITY_" + bit), bit
        assert caps & telemetry.CAPABILITY_SET_ACTUATOR_TARGET
        assert not caps & mavlink2.MAV_PROTOCOL_CAPABILITY_FTP        # MAVFTP is refused (NAK), not offered
        await v.stop(); c.close()
    _run(main())


def _mission_item(c, seq, cmd=mavlink2.MAV_CMD_NAV_WAYPOINT, north=0.0, alt=10.0, mtype=0, v=None, p1=0.0):
    lat, lon, _ = v.geo.to_mavlink_int(north, 0.0, 0.0)
    return c.mav.mission_item_int_encode(1, 1, seq, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
                                         p1, 0.0, 0.0, math.nan, lat, lon, alt, mtype)


async def _upload(v, c, items, mtype=0):
    c.send(c.mav.mission_count_encode(1, 1, len(items), mtype))
    acks = []
    for _ in range(len(items) + 2):
        await v.advance(0.02)
        for m in _drain(c):
            if m.get_type() == "MISSION_REQUEST_INT":
                c.send(items[m.seq], allow_nonfinite=True)
            elif m.get_type() == "MISSION_ACK":
                acks.append(m)
    return acks


def test_mission_upload_download_set_current_and_clear_over_udp():
    """Mission protocol on a real link: upload (MISSION_INT), MISSION_CURRENT, download, set current, clear."""
    async def main():
        v, c = await _setup()
        items = [_mission_item(c, 0, mavlink2.MAV_CMD_NAV_TAKEOFF, v=v),
                 _mission_item(c, 1, north=20.0, v=v), _mission_item(c, 2, mavlink2.MAV_CMD_NAV_LAND, v=v)]
        acks = await _upload(v, c, items)
        assert [(a.type, a.target_system, a.target_component) for a in acks] == [(0, 255, 190)]
        assert len(v.missions.plans[0]) == 3
        await v.advance(1.1)
        mc = _of(_drain(c), "MISSION_CURRENT")
        assert mc and mc[-1].seq == 0 and mc[-1].total == 3
        # download
        c.send(c.mav.mission_request_list_encode(1, 1, 0))
        await v.advance(0.02)
        assert _of(_drain(c), "MISSION_COUNT")[0].count == 3
        got = []
        for s in range(3):
            c.send(c.mav.mission_request_int_encode(1, 1, s, 0))
            await v.advance(0.02)
            got += _of(_drain(c), "MISSION_ITEM_INT")
        c.send(c.mav.mission_ack_encode(1, 1, 0, 0))
        assert [(m.seq, m.command, m.x, m.y) for m in got] == [(m.seq, m.command, m.x, m.y) for m in items]
        north, east = v.geo.project(got[1].x * 1e-7, got[1].y * 1e-7)
        assert (north, east) == pytest.approx((20.0, 0.0), abs=0.02)
        # set current: the message and the command; out of range is refused
        c.send(c.mav.mission_set_current_encode(1, 1, 2))
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, 1.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, 7.0))
        await v.advance(0.02)
        msgs = _drain(c)
        assert [m.seq for m in _of(msgs, "MISSION_CURRENT")][:2] == [2, 1]
        assert [a.result for a in _of(msgs, "COMMAND_ACK")] == [mavlink2.MAV_RESULT_ACCEPTED,
                                                                 mavlink2.MAV_RESULT_DENIED]
        assert v.autopilot.mission_current_seq == 1
        # clear
        c.send(c.mav.mission_clear_all_encode(1, 1, 0))
        await v.advance(0.02)
        assert _of(_drain(c), "MISSION_ACK")[0].type == 0 and v.missions.plans[0] == ()
        await v.stop(); c.close()
    _run(main())


def test_geofence_and_rally_upload():
    async def main():
        v, c = await _setup()
        fence = [c.mav.mission_item_int_encode(1, 1, 0, mavlink2.MAV_FRAME_GLOBAL_INT,
                                               mavlink2.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 1, 50.0, 0, 0, 0,
                                               *v.geo.to_mavlink_int(0, 0, 0)[:2], 0.0, 1)]
        assert [a.type for a in await _upload(v, c, fence, 1)] == [0]
        rally = [_mission_item(c, 0, mavlink2.MAV_CMD_NAV_RALLY_POINT, north=5.0, v=v, mtype=2)]
        assert [a.type for a in await _upload(v, c, rally, 2)] == [0]
        assert len(v.missions.plans[1]) == 1 and len(v.missions.plans[2]) == 1
        await v.stop(); c.close()
    _run(main())


def test_long_statustext_goes_out_in_chunks():
    """STATUSTEXT longer than 50 characters: chunks with one id and chunk_seq 0, 1, ...; 100 characters end
    with an empty chunk (the receiver sees the end at the NUL)."""
    async def main():
        v, c = await _setup()
        for text in ("A" * 50 + "B" * 50 + "tail", "x" * 100, "short"):
            v.statustext(mavlink2.MAV_SEVERITY_WARNING, text)
            await v.advance(0.02)
            st = _of(_drain(c), "STATUSTEXT")
            joined = "".join(m.text for m in st)
            assert joined == text
            assert [m.chunk_seq for m in st] == list(range(len(st)))
            assert len({m.id for m in st}) == 1 and (st[0].id != 0) == (len(text) > 50)
            if text == "x" * 100:
                assert len(st) == 3 and st[-1].text == ""
        await v.stop(); c.close()
    _run(main())


def test_set_message_interval_and_request_message_for_every_message_the_vehicle_sends():
    """Every streamed message and LANDING_TARGET: SET_MESSAGE_INTERVAL ACCEPTED, REQUEST_MESSAGE answered."""
    async def main():
        v, c = await _setup()
        names = list(telemetry.DEFAULT_RATES_HZ) + ["AUTOPILOT_VERSION", "LANDING_TARGET"]
        await v.advance(0.1)                      # a camera frame exists
        for name in names:
            mid = float(getattr(mavlink2, "MAVLINK_MSG_ID_" + name))
            _drain(c)
            c.send(_cmd(c, mavlink2.MAV_CMD_REQUEST_MESSAGE, mid))
            await v.advance(0.03)
            msgs = _drain(c)
            assert [a.result for a in _of(msgs, "COMMAND_ACK")] == [0], name
            assert _of(msgs, name), name
            if name != "AUTOPILOT_VERSION":
                c.send(_cmd(c, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 200000.0))
                await v.advance(0.03)
                assert [a.result for a in _of(_drain(c), "COMMAND_ACK")] == [0], name
        await v.advance(2.0)
        msgs = _drain(c)
        assert 9 <= len(_of(msgs, "LANDING_TARGET")) <= 11        # 5 Hz instead of 50 Hz
        assert 9 <= len(_of(msgs, "HEARTBEAT")) <= 11
        c.send(_cmd(c, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink2.MAVLINK_MSG_ID_LANDING_TARGET), -1.0))
        await v.advance(0.5)
        assert not _of(_drain(c), "LANDING_TARGET")
        # replies and events are not streams: UNSUPPORTED (docs/sim_bridge.md)
        for name in telemetry.EVENT_MESSAGES:
            c.send(_cmd(c, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(getattr(mavlink2, "MAVLINK_MSG_ID_" + name)),
                        100000.0))
        await v.advance(0.05)
        acks = _of(_drain(c), "COMMAND_ACK")
        assert [a.result for a in acks] == [mavlink2.MAV_RESULT_UNSUPPORTED] * len(telemetry.EVENT_MESSAGES)
        await v.stop(); c.close()
    _run(main())


def test_mavftp_requests_get_a_nak():
    async def main():
        v, c = await _setup()
        req = bytearray(251)
        req[0:2] = (7).to_bytes(2, "little"); req[3] = 3          # seq 7, ListDirectory
        c.send(c.mav.file_transfer_protocol_encode(0, 1, 1, req))
        await v.advance(0.02)
        ftp = _of(_drain(c), "FILE_TRANSFER_PROTOCOL")
        assert len(ftp) == 1 and (ftp[0].target_system, ftp[0].target_component) == (255, 190)
        p = bytes(ftp[0].payload)
        assert int.from_bytes(p[0:2], "little") == 8 and p[3] == 129 and p[5] == 3 and p[4] == 1 and p[12] > 0
        await v.stop(); c.close()
    _run(main())


# ------------------------------------------------------------------ inputs checked (docs/sim_bridge.md)
ACTUATOR_REFUSED = [[1.5, 0, 0, 0], [0, 1e9, 0, 0], [0, 0, -1.01, 0], [math.nan, 0, 0, 0], [0, 0, 0, math.inf]]


def test_actuator_controls_outside_minus_one_one_are_rejected_and_counted():
    """SET_ACTUATOR_CONTROL_TARGET outside PX4's [-1, 1] or non-finite: rejected and counted, never clipped."""
    async def main():
        v, c = await _setup()
        for k, controls in enumerate(ACTUATOR_REFUSED, start=1):
            c.send(c.mav.set_actuator_control_target_encode(0, 0, 1, 1, controls + [0.0] * 4),
                   allow_nonfinite=True)
            await v.advance(0.05)
            assert v.counters.setpoints_rejected == k, controls
            assert v.autopilot.setpoint is None and v.last_reject_reason
        await v.stop(); c.close()
    _run(main())


COMMANDS_DENIED = [
    (mavlink2.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, math.inf)),
    (mavlink2.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, -math.inf)),
    (mavlink2.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 2.0e4)),
    (mavlink2.MAV_CMD_NAV_TAKEOFF, (math.inf,)),
    (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,)),
    (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, math.inf)),
    (mavlink2.MAV_CMD_DO_SET_MODE, (1.0, 300.0)),
    (mavlink2.MAV_CMD_DO_SET_MODE, (1.0, math.nan, 0)),
    (mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, math.inf)),
    (mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, (math.inf,)),
    (mavlink2.MAV_CMD_MISSION_START, (-3.0,)),
    (mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, (math.nan,)),
    (mavlink2.MAV_CMD_DO_REPOSITION, (-1, 1, 0, math.nan, 95.0, 8.5, 500.0)),
    (mavlink2.MAV_CMD_DO_REPOSITION, (-1, 1, 0, math.nan, 47.4, 200.0, 500.0)),
    (mavlink2.MAV_CMD_DO_REPOSITION, (-1, 1, 0, math.nan, 47.4, 8.5, math.inf)),
    (mavlink2.MAV_CMD_DO_REPOSITION, (1e6, 1, 0, math.nan, 47.4, 8.5, 500.0)),
    (mavlink2.MAV_CMD_DO_CHANGE_SPEED, (1, math.nan)),
    (mavlink2.MAV_CMD_DO_CHANGE_SPEED, (1, 1e4)),
    (mavlink2.MAV_CMD_DO_CHANGE_SPEED, (7, 5.0)),
    (mavlink2.MAV_CMD_DO_ORBIT, (math.inf, 1.0)),
    (mavlink2.MAV_CMD_DO_ORBIT, (10.0, 1.0, 9.0)),
    (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, math.nan)),
    (mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (-5.0, 1000.0)),
    (mavlink2.MAV_CMD_REQUEST_MESSAGE, (math.inf,)),
    (mavlink2.MAV_CMD_GET_HOME_POSITION, (0, 0, 0, 0, 0, -math.inf)),
]


def test_commands_with_nonfinite_or_out_of_range_params_are_denied():
    """Every supported command: an infinite parameter, NaN where NaN means nothing, or a value out of range
    is DENIED and counted before it reaches the autopilot; the vehicle keeps its mode and arming."""
    async def main():
        v, c = await _setup()
        mode, armed = v.autopilot.mode, v.autopilot.armed
        for k, (command, params) in enumerate(COMMANDS_DENIED, start=1):
            c.send(_cmd(c, command, *params), allow_nonfinite=True)
            await v.advance(0.05)
            acks = _of(_drain(c), "COMMAND_ACK")
            assert [(a.command, a.result) for a in acks] == [(command, mavlink2.MAV_RESULT_DENIED)], params
            assert v.counters.commands_denied_input == k, params
            assert (v.autopilot.mode, v.autopilot.armed) == (mode, armed), params
        await v.stop(); c.close()
    _run(main())


def test_mission_items_with_nonfinite_or_out_of_range_fields_are_refused():
    async def main():
        v, c = await _setup()
        bad = c.mav.mission_item_int_encode(1, 1, 0, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                            mavlink2.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                            950_000_000, 85455940, 10.0, 0)
        acks = await _upload(v, c, [bad])
        assert [a.type for a in acks] == [mavlink2.MAV_MISSION_INVALID_PARAM5_X] and v.missions.plans[0] == ()
        await v.stop(); c.close()
    _run(main())


def test_param_set_refusals_keep_the_value_and_say_why():
    """PARAM_SET: unknown name (STATUSTEXT, no echo), wrong type (STATUSTEXT + unchanged echo); out of the
    documented range: stored and echoed as PX4 does (flown at the nearest bound)."""
    async def main():
        v, c = await _setup()
        before = v.params["MPC_LAND_SPEED"]
        c.send(c.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink2.MAV_PARAM_TYPE_REAL32))
        c.send(c.mav.param_set_encode(1, 1, b"MPC_LAND_SPEED", 1.0, mavlink2.MAV_PARAM_TYPE_INT32))
        c.send(c.mav.param_set_encode(1, 1, b"MPC_LAND_SPEED", -5.0, mavlink2.MAV_PARAM_TYPE_REAL32))
        await v.advance(0.05)
        msgs = _drain(c)
        assert [p.param_value for p in _of(msgs, "PARAM_VALUE")] == [pytest.approx(before), -5.0]
        texts = [m.text for m in _of(msgs, "STATUSTEXT")]
        assert len(texts) == 2 and "NO_SUCH_PARAM" in texts[0]
        assert v.params.stored("MPC_LAND_SPEED") == -5.0
        assert v.params["MPC_LAND_SPEED"] == v.params.specs["MPC_LAND_SPEED"].minimum
        await v.stop(); c.close()
    _run(main())


# ------------------------------------------------------------------ commands routed to the autopilot
def _cmd_int(c, command, frame, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0):
    return c.mav.command_int_encode(1, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)


async def _airborne(v, c):
    """The vehicle flying in HOLD (armed and climbed if it booted on the ground)."""
    if v.autopilot.landed:
        c.send(_cmd(c, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                    v.config.home[2] + 10.0), allow_nonfinite=True)
        assert await v.run_until(lambda s: s.autopilot.mode == "HOLD" and not s.autopilot.landed
                                 and s.plant.state.quad_position[2] < -9.0, 40.0)
    _drain(c)


def test_reposition_with_command_int_flies_to_the_global_point():
    """DO_REPOSITION as MAVSDK's goto_location sends it (COMMAND_INT, GLOBAL_INT, AMSL) arrives there."""
    async def main():
        v, c = await _setup()
        await _airborne(v, c)
        lat, lon, _ = v.geo.to_mavlink_int(8.0, -4.0, 0.0)
        c.send(_cmd_int(c, mavlink2.MAV_CMD_DO_REPOSITION, mavlink2.MAV_FRAME_GLOBAL_INT, -1.0, 1.0, 0.0,
                        math.nan, lat, lon, v.config.home[2] + 12.0), allow_nonfinite=True)
        await v.advance(0.05)
        assert [a.result for a in _of(_drain(c), "COMMAND_ACK")] == [mavlink2.MAV_RESULT_ACCEPTED]
        assert await v.run_until(lambda s: np.linalg.norm(np.asarray(s.plant.state.quad_position)
                                                          - [8.0, -4.0, -12.0]) < 0.5, 40.0)
        await v.stop(); c.close()
    _run(main())


def test_orbit_change_speed_rtl_and_mission_start_reach_the_autopilot():
    async def main():
        v, c = await _setup()
        await _airborne(v, c)
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_CHANGE_SPEED, 1.0, 3.0, -1.0))
        c.send(_cmd(c, mavlink2.MAV_CMD_DO_ORBIT, 5.0, 1.0, 0.0, math.nan, math.nan, math.nan, math.nan),
               allow_nonfinite=True)
        await v.advance(0.05)
        assert [(a.command, a.result) for a in _of(_drain(c), "COMMAND_ACK")] == [
            (mavlink2.MAV_CMD_DO_CHANGE_SPEED, mavlink2.MAV_RESULT_ACCEPTED),
            (mavlink2.MAV_CMD_DO_ORBIT, mavlink2.MAV_RESULT_ACCEPTED)]
        await v.advance(8.0)
        r = np.asarray(v.plant.state.quad_position)
        assert 3.5 < math.hypot(r[0], r[1]) < 6.5          # circling the point it was at, 5 m out
        # a mission: MISSION_START flies it (MISSION_CURRENT / MISSION_ITEM_REACHED come from the autopilot)
        items = [_mission_item(c, 0, north=10.0, v=v), _mission_item(c, 1, north=20.0, v=v)]
        assert [a.type for a in await _upload(v, c, items)] == [0]
        c.send(_cmd(c, mavlink2.MAV_CMD_MISSION_START, 0.0, 0.0))
        await v.advance(0.05)
        assert [a.result for a in _of(_drain(c), "COMMAND_ACK")] == [mavlink2.MAV_RESULT_ACCEPTED]
        assert v.autopilot.mode == "MISSION"
        reached = []
        for _ in range(60):
            await v.advance(1.0)
            reached += [m.seq for m in _of(_drain(c), "MISSION_ITEM_REACHED")]
            if 1 in reached:
                break
        assert reached[:1] == [0] and 1 in reached
        # RTL: NAV_RETURN_TO_LAUNCH
        c.send(_cmd(c, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH))
        await v.advance(0.05)
        assert [a.result for a in _of(_drain(c), "COMMAND_ACK")] == [mavlink2.MAV_RESULT_ACCEPTED]
        assert v.autopilot.mode == "RTL"
        await v.stop(); c.close()
    _run(main())


def test_every_documented_setpoint_refusal():
    """docs/sim_bridge.md, 'What the vehicle refuses', setpoints: each rule rejects and counts one message."""
    async def main():
        v, c = await _setup()
        m = c.mav
        F, nan, inf = mavlink2.MAV_FRAME_LOCAL_NED, math.nan, math.inf
        sp = lambda frame=F, mask=POS_ONLY, x=0.0, yaw_rate=0.0, ax=0.0: m.set_position_target_local_ned_encode(  # noqa: E731
            0, 1, 1, frame, mask, x, 0.0, -10.0, 0, 0, 0, ax, 0, 0, 0.0, yaw_rate)
        att = lambda q=(1, 0, 0, 0), thrust=0.5, mask=0: m.set_attitude_target_encode(  # noqa: E731
            0, 1, 1, mask, list(q), 0.0, 0.0, 0.0, thrust)
        act = lambda u, group=0: m.set_actuator_control_target_encode(0, group, 1, 1, u)  # noqa: E731
        refused = [
            sp(frame=mavlink2.MAV_FRAME_GLOBAL_INT),                  # a frame PX4's receiver does not take
            sp(mask=POS_ONLY | 512),                                  # force setpoint
            att(q=(2.0, 0, 0, 0)), att(thrust=nan),                   # |q| != 1, thrust not finite
            att(mask=0x83),                                           # attitude and roll/pitch rates ignored
            act([1.5, 0, 0, 0, 0, 0, 0, 0]), act([0.5] * 4 + [0] * 4, group=1),  # range, group
            act([0.5] * 4 + [0.5, 0, 0, 0]),                          # channels 4..7 not 0
        ]
        why = ["coordinate_frame", "force", "norm", "thrust nan", "publishes no setpoint", "[-1, 1]", "group_mlx",
               "controls[4..7]"]
        for k, (msg, reason) in enumerate(zip(refused, why), start=1):
            c.send(msg, allow_nonfinite=True)
            await v.advance(0.03)
            assert v.counters.setpoints_rejected == k and reason in v.last_reject_reason, v.last_reject_reason
        assert v.autopilot.setpoint is None and v.state_is_finite()
        await v.stop(); c.close()
    _run(main())
