"""`slungload fly` as a separate process against the simulated vehicle over real UDP sockets:
the safety behaviour of thesis sec. 5.1 (link loss, Ctrl-C) and the flight log."""
from __future__ import annotations

import asyncio
import math
import os
import signal
import sys
import time
from pathlib import Path

import pytest


from fly_process import LOADED_MACHINE_PARAMS, SCHEDULE, read_until, start_fly, start_vehicle  # noqa: F401


def test_link_lost_makes_fly_exit_nonzero_quickly(run_dir):
    """Safety (sec. 5.1): when the vehicle dies mid-flight (its process gone: no more telemetry), `fly`
    stops the schedule, commands HOLD and exits non-zero (3) saying the link was lost (no hang)."""
    async def main():
        proc, port, lines = await start_fly(run_dir)
        vehicle = await start_vehicle(port)
        try:
            assert await read_until(proc, "OFFBOARD", lines, 30.0), "".join(lines)
            await asyncio.sleep(1.0)                      # mid-flight
            t_kill = time.monotonic()
            await vehicle.stop()                          # the vehicle is gone: sockets closed, silence
            rc = await asyncio.wait_for(proc.wait(), 10.0)
            t_exit = time.monotonic() - t_kill
            rest = (await proc.stderr.read()).decode(errors="replace")
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, t_exit, "".join(lines) + rest
    rc, t_exit, err = asyncio.run(main())
    print(f"fly exited {t_exit:.3f} s after the vehicle died")
    # the silence trips two honest stops 0.1 s apart: the link watchdog (0.5 s, exit 3) and the envelope's telemetry
    # age (0.4 s, exit 6, which a starved fly's late control tick can see first: once in a loaded run, load 9-15)
    assert rc in (3, 6), err
    if rc == 3:
        assert err.count("link lost") == 1, err      # each message printed once
    else:
        assert "telemetry_age_s" in err, err
    # exit 3 with "link lost" is the watchdog's exit (0.5 s of silence, docs/companion.md); a hang is cut by
    # wait_for above. How fast it exits is a measurement (printed above), not a claim of this test.
    assert (run_dir / "log" / "history.csv").exists() and (run_dir / "log" / "metrics.json").exists()


def test_sigint_leaves_vehicle_in_hold(run_dir):
    """Safety (sec. 5.1): Ctrl-C (SIGINT) mid-flight stops the maneuvers, holds position and leaves OFFBOARD:
    the vehicle ends in HOLD (PX4 AUTO.LOITER), not OFFBOARD, and `fly` exits 130. The link is MAVLink 2
    signed with a key file (a vehicle with the key accepts the companion's frames and nothing else)."""
    import json

    key = bytes(range(32))
    key_file = run_dir / "signing.key"
    key_file.write_text(key.hex())

    async def main():
        proc, port, lines = await start_fly(run_dir, output="attitude", key_file=key_file)
        vehicle = await start_vehicle(port, key)
        try:
            assert await read_until(proc, "OFFBOARD", lines, 30.0), "".join(lines)
            # inside the maneuver: wait for the vehicle to be 0.3 m into the 2 m hop (its state, not the
            # wall clock: a stalled machine must not let the hop finish before the SIGINT)
            for _ in range(3000):
                if float(vehicle.plant.state.quad_position[0]) > 0.3:
                    break
                await asyncio.sleep(0.01)
            x_at_sigint = float(vehicle.plant.state.quad_position[0])
            proc.send_signal(signal.SIGINT)
            rc = await asyncio.wait_for(proc.wait(), 10.0)
            rest = (await proc.stderr.read()).decode(errors="replace")
            await asyncio.sleep(0.5)
            mode = vehicle.autopilot.mode
            modes = [m for _, m in vehicle.mode_history]
            x_after = float(vehicle.plant.state.quad_position[0])
            rejected = sum(link.stats.dropped_unsigned for link in vehicle.links)
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, mode, modes, x_at_sigint, x_after, rejected, "".join(lines) + rest
    rc, mode, modes, x0, x1, rejected, err = asyncio.run(main())
    assert rejected == 0
    assert rc == 130, err
    assert "OFFBOARD" in modes
    assert mode == "HOLD", (mode, modes, err)
    metrics = json.loads((run_dir / "log" / "metrics.json").read_text())
    # the 2 m hop was interrupted and stopped shaped: the vehicle holds where the stop brought it to rest (the
    # ZV schedule's ZVD stop from 0.85 m/s: 1.875 m planned, 1.82 m flown, beginning ~0.25 m past the SIGINT's
    # position: the request's latency and the plan's 0.3 s look-ahead), not somewhere the schedule went on to
    assert metrics["stop_mode"] == "shaped" and metrics["stop_reason"] == "interrupt", metrics
    assert abs(metrics["stop_distance_m"] - metrics["stop_planned_distance_m"]) < 0.2, metrics
    assert x1 - x0 < metrics["stop_planned_distance_m"] + 0.5, (x0, x1, metrics["stop_planned_distance_m"])
    assert metrics["exit_code"] == 130 and metrics["final_mode"] == "HOLD"
    # an interruption is reported as one, not as a control failure
    assert metrics["completed"] is False and metrics["stable"] is None
    from companion.flightlog import new_file_mode
    for name in ("metrics.json", "history.csv"):      # readable like the tlog (not mkstemp's 0600)
        assert (run_dir / "log" / name).stat().st_mode & 0o777 == new_file_mode(), name


def test_vehicle_link_decodes_px4_telemetry():
    """The companion's telemetry intake: ODOMETRY's body-frame (FRD) velocity is rotated to NED with
    the message's own quaternion (eq. (3.2)); LANDING_TARGET angles become the Pixy's tan values
    (sec. 5.3); a COMMAND_ACK resolves the pending COMMAND_LONG; the PX4 custom mode is decoded."""
    import numpy as np
    from pymavlink.dialects.v20 import common as mavlink2

    from companion.frames import euler_to_quat, quat_to_rotation
    from companion.mavlink import px4_modes
    from companion.mavlink.link import VehicleLink

    class _FakeTransport:  # only what VehicleLink touches when handling messages
        def __init__(self):
            self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            self.sent = []
            self.address = "test"

        def send(self, msg):
            self.sent.append(msg)
            return True

    async def main():
        tr = _FakeTransport()
        vl = VehicleLink(tr, g=9.81)
        mav = tr.mav
        main_mode, sub = px4_modes.mode_from_name("OFFBOARD")
        hb = mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4,
                                  px4_modes.BASE_MODE_CUSTOM | px4_modes.BASE_MODE_ARMED,
                                  px4_modes.encode_custom_mode(main_mode, sub), mavlink2.MAV_STATE_ACTIVE)
        hb.pack(mav)
        vl.handle(hb)
        assert vl.target_system == 1 and vl.telemetry.mode == "OFFBOARD" and vl.telemetry.armed
        q = euler_to_quat(0.1, -0.2, 1.0)
        v_ned = np.array([3.0, -1.0, 0.5])
        v_body = quat_to_rotation(q).T @ v_ned
        od = mav.odometry_encode(2_500_000, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
                                 1.0, 2.0, -3.0, list(q), *v_body, 0.1, 0.2, 0.3, [math.nan] + [0.0] * 20,
                                 [math.nan] + [0.0] * 20, 0, 0, 100)
        od.pack(mav)
        vl.handle(od)
        tel = vl.telemetry
        assert tel.valid and tel.t_s == 2.5
        np.testing.assert_allclose(tel.velocity, v_ned, atol=1e-5)     # float32 on the wire
        np.testing.assert_allclose(tel.position, [1, 2, -3], atol=1e-6)
        lt = mav.landing_target_encode(2_500_000, 0, mavlink2.MAV_FRAME_BODY_FRD, math.atan(0.3),
                                       math.atan(-0.1), 0.0, 0.0, 0.0)
        lt.pack(mav)
        vl.handle(lt)
        assert tel.camera.tan_x == pytest.approx(0.3, rel=1e-6) and tel.camera.tan_y == pytest.approx(-0.1, rel=1e-5)
        task = asyncio.ensure_future(vl.set_mode("HOLD", timeout_s=1.0))
        await asyncio.sleep(0)
        cmd = tr.sent[-1]
        assert cmd.get_type() == "COMMAND_LONG" and cmd.command == mavlink2.MAV_CMD_DO_SET_MODE
        assert (int(cmd.param2), int(cmd.param3)) == px4_modes.mode_from_name("HOLD")
        ack = mav.command_ack_encode(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_RESULT_ACCEPTED, 0, 0, 245, 191)
        ack.pack(mav)
        vl.handle(ack)
        await asyncio.wait_for(task, 1.0)
    asyncio.run(main())


@pytest.mark.xdist_group("px4_burst")     # free-running at 4x: not beside a PX4 at --speed max
def test_fly_arm_and_land_end_to_end(run_dir):
    """`fly --arm --land` against the simulated vehicle at 4x real time (real UDP sockets, the control
    task on the vehicle's clock): --arm is sent to the already armed vehicle (the thesis's flights start
    from a hover, and PX4 accepts arming an armed vehicle: ACCEPTED, nothing changes); after the schedule
    LAND is commanded, the vehicle descends at MPC_LAND_SPEED, sets the payload down and then itself
    (ground contact), PX4's land detector reports MAV_LANDED_STATE_ON_GROUND in EXTENDED_SYS_STATE,
    COM_DISARM_LAND later it disarms, and fly exits 0 having seen both."""
    import json

    import numpy as np
    from pymavlink.dialects.v20 import common as mavlink2

    async def main():
        proc, port, _ = await start_fly(run_dir, args=("--arm", "--land", "--clock", "vehicle", "--quiet"))
        vehicle = await start_vehicle(port, speed=4.0, altitude_m=4.0, params=LOADED_MACHINE_PARAMS)
        arm_cmds = []
        vehicle.add_listener(lambda msg, link: arm_cmds.append(msg.param1) if msg.get_type() == "COMMAND_LONG"
                             and msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM else None)
        samples = []        # (vehicle time, mode, quad z, quad vz, payload z, landed) at every vehicle tick

        def sample(v):      # on the vehicle's own ticks: uniform in vehicle time however loaded the machine is
            s = v.plant.state
            samples.append((v.time_s, v.autopilot.mode, float(s.quad_position[2]), float(s.quad_velocity[2]),
                            float(s.payload_position[2]), v.autopilot.landed))
        vehicle.add_tick_hook(sample)
        try:
            err_task = asyncio.create_task(proc.stderr.read())
            while proc.returncode is None and vehicle.time_s < 60.0:
                await asyncio.sleep(0.01)
            if proc.returncode is None:
                proc.kill()
            rc = await asyncio.wait_for(proc.wait(), 5.0)
            err = (await asyncio.wait_for(err_task, 5.0)).decode(errors="replace")
            err += f"\n(vehicle at t={vehicle.time_s:.2f} s: {vehicle.status_line()})"
            state = (vehicle.autopilot.landed, vehicle.autopilot.armed, vehicle.autopilot.landed_state,
                     [t for _, _, t in vehicle.statustexts])
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, err, arm_cmds, samples, state

    rc, err, arm_cmds, samples, (landed, armed, landed_state, texts) = asyncio.run(main())
    assert rc == 0, err
    assert arm_cmds and all(p == 1.0 for p in arm_cmds), arm_cmds          # --arm was sent (arm, not disarm)
    assert "landed (EXTENDED_SYS_STATE ON_GROUND) and disarmed" in err, err
    assert landed and not armed and landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
    assert "Landing detected" in texts and "Disarmed by landing" in texts
    # the descent: at MPC_LAND_SPEED (0.7 m/s) once the speed has settled (from 0.5 s after LAND
    # to 0.5 s before touchdown)
    land = [x for x in samples if x[1] == "LAND" and not x[5]]
    assert land, "the vehicle never flew in LAND"
    t_land = land[0][0]
    t_touch = next(x[0] for x in land if x[2] > -0.01)      # the gear touches (CoM at home level)
    steady = np.array([x[3] for x in land if t_land + 0.5 <= x[0] <= t_touch - 0.5])
    assert len(steady) >= 5 and abs(float(np.median(steady)) - 0.7) < 0.05, steady
    # landed: the quadrotor stands on its gear at home level (CoM z = 0), the payload lies on the ground
    landed_samples = [x for x in samples if x[5]]
    assert landed_samples and abs(landed_samples[0][2]) < 0.01, landed_samples[:3]
    ground_z = vehicle_ground_z = 0.30 - 0.05      # PlantConfig: gear height 0.30 m, payload bottom 0.05 m
    assert abs(landed_samples[0][4] - ground_z) < 0.01 and max(x[4] for x in samples) < vehicle_ground_z + 0.002
    metrics = json.loads((run_dir / "log" / "metrics.json").read_text())
    # after the disarm PX4 v1.17 SITL reports OFFBOARD (disarmed) while the companion still streams (measured:
    # HEARTBEAT custom mode 0x60000, base mode 17); serve answers the same
    assert metrics["exit_code"] == 0 and metrics["final_mode"] in ("LAND", "OFFBOARD")


@pytest.mark.xdist_group("px4_burst")     # free-running at 4x: not beside a PX4 at --speed max
def test_fly_started_right_after_boot_waits_until_the_vehicle_is_ready(run_dir):
    """`fly --arm` started as the vehicle boots (serve's PX4 readiness: GPS fix, HOME_POSITION,
    STANDBY, pre-arm bit over 4 s, arming TEMPORARILY_REJECTED before) says what it waits for, arms once
    ready, flies and lands: exit 0, and heights are measured from home."""
    import json

    async def main():
        proc, port, lines = await start_fly(run_dir, args=("--arm", "--land", "--clock", "vehicle", "--quiet"))
        vehicle = await start_vehicle(port, speed=4.0, start="ground", ready_delay_s=4.0, params=LOADED_MACHINE_PARAMS)
        try:
            rc = await asyncio.wait_for(proc.wait(), 120.0)
            err = "".join(lines) + (await proc.stderr.read()).decode(errors="replace")
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, err

    rc, err = asyncio.run(main())
    assert rc == 0, err
    assert "waiting for" in err and "vehicle ready to arm" in err, err
    assert err.index("vehicle ready to arm") < err.index("armed on the ground")
    m = json.loads((run_dir / "log" / "metrics.json").read_text())
    assert m["height_reference"] == "home" and m["ekf_origin_height_above_home_m"] == 0.0
