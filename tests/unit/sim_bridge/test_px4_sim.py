"""The plant as a PX4 simulator, checked against a scripted PX4 (tests/support/px4_peer.py, from PX4's source behaviour).

Protocol rules from PX4-Autopilot ``SimulatorMavlink.cpp``/``.hpp`` (lockstep, units,
fields_updated, HIL_GPS, ground truth on request); physics from the plant.
"""
import math

import numpy as np
import pytest
from px4_peer import Px4Peer
from px4_sim_server import Running

from companion.control.allocation import mixer_matrix
from companion.geo import GeoReference
from companion.params import VehicleParams
from sim_bridge.px4_sim.hil_sensors import (BARO_BITS, MAG_BITS, PX4_DEFAULT_HOME, HilSensorConfig, isa_altitude_m,
                                    isa_pressure_pa)
from sim_bridge.px4_sim.simulator import PX4_OUTPUT_OF_MOTOR, Px4SimConfig, Px4Simulator, rpm_from_controls
from sim_bridge.px4_sim.params_file import hover_output, rotor_thrust_N

VEHICLE = VehicleParams.from_toml()
PERIOD_US = 4000


@pytest.fixture
def quiet_sim():
    """Noise-free sensors: exact physics checks."""
    return Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))


@pytest.fixture
def running(request):
    items = []

    def start(sim, **kw):
        r = Running(sim, **kw)
        items.append(r)
        return r
    yield start
    for r in items:
        r.close()


# ------------------------------------------------------------------ motor order and ESC curve
def test_px4_quadx_order_is_the_order_of_eq_3_48():
    """PX4 iris (10016_none_iris) CA_ROTORi positions and KM signs give the moment signs of eq. (3.48)'s columns.

    PX4's rotor effectiveness: moment = CT (p x (0, 0, -1)) + CT KM (0, 0, 1) = CT (-py, px, KM).
    """
    px4_iris = [(0.1515, 0.245, 0.05), (-0.1515, -0.1875, 0.05), (0.1515, -0.245, -0.05), (-0.1515, 0.1875, -0.05)]
    m = mixer_matrix(VEHICLE)
    for motor in range(4):
        px, py, km = px4_iris[PX4_OUTPUT_OF_MOTOR[motor]]
        assert np.sign(m[1, motor]) == np.sign(-py)     # roll moment
        assert np.sign(m[2, motor]) == np.sign(px)      # pitch moment
        assert np.sign(m[3, motor]) == np.sign(km)      # yaw reaction: KM > 0 is CCW


def test_controls_map_through_the_esc_curve():
    """u = 1 is PWM 2000 = 7800 RPM (eq. (5.13)); thrust rises with u; four rotors at hover_output carry the weight."""
    assert rpm_from_controls([1, 1, 1, 1], VEHICLE) == pytest.approx([7800.0] * 4, rel=2e-3)
    u = np.linspace(0.0, 1.0, 21)
    t = rotor_thrust_N(VEHICLE, u)
    assert np.all(np.diff(t) >= 0)
    u_h = hover_output(VEHICLE)
    assert 4 * rotor_thrust_N(VEHICLE, u_h)[0] == pytest.approx(VEHICLE.total_mass_kg * VEHICLE.gravity_m_s2, rel=1e-6)


def test_standard_atmosphere():
    """ISA: 101325 Pa at sea level, 89875 Pa at 1000 m; pressure altitude inverts it."""
    assert isa_pressure_pa(0.0) == pytest.approx(101325.0)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=1.0)
    assert isa_altitude_m(isa_pressure_pa(488.0)) == pytest.approx(488.0, abs=1e-6)


# ------------------------------------------------------------------ lockstep
def test_a_quiet_px4_keeps_its_clock_running_and_lockstep_resumes(quiet_sim, running):
    """PX4 v1.17 publishes no actuator outputs for a while after some mode requests (DO_SET_MODE OFFBOARD
    while disarmed, no setpoints: measured on the binary). The first unanswered sample waits the full lockstep
    timeout (PX4's Gazebo bridge's poll timeout); the following ones wait one sensor period each, so PX4's
    clock runs on (a full timeout per sample crawled at 4 ms of PX4 time per wall second); the first answer
    again restores lockstep (no step without an answer)."""
    r = running(quiet_sim)
    r.server.lockstep_timeout_s = 0.3
    peer = Px4Peer(r.port)
    peer.boot()
    assert peer.fly(50) == 50
    quiet = []
    for _ in range(60):                      # 60 samples unanswered: they keep coming, one period apart
        msg = peer.next_sensor(timeout_s=2.0)
        assert msg is not None, "physics stopped while PX4 was quiet"
        quiet.append(msg.time_usec)
    assert np.all(np.diff(quiet) == PERIOD_US)
    c = r.server.counters
    assert c["lockstep_timeouts"] == 1 and c["unanswered_steps"] >= 58
    assert peer.fly(20) == 20                # PX4 answers again: lockstep
    assert peer.next_sensor(timeout_s=0.1) is not None      # the sample after the last answer ...
    assert peer.next_sensor(timeout_s=0.15) is None         # ... then nothing until it is answered
    assert r.server.counters["lockstep_timeouts"] == 1


def test_lockstep_time_and_no_step_without_actuator(quiet_sim, running):
    """time_usec rises by exactly one period per HIL_SENSOR; physics waits for PX4's answer."""
    r = running(quiet_sim)
    peer = Px4Peer(r.port)
    peer.boot()
    assert peer.fly(200) == 200
    last = peer.next_sensor()
    times = np.array([m.time_usec for m in peer.sensors])
    assert np.all(np.diff(times) == PERIOD_US) and times[0] == PERIOD_US
    # PX4's clock is time_usec: ours now equals the last sample's
    assert peer.clock_us == last.time_usec == quiet_sim.time_usec
    steps = quiet_sim.counters["steps"]
    assert peer.next_sensor(timeout_s=0.3) is None          # unanswered: no new sample ...
    assert quiet_sim.counters["steps"] == steps              # ... and no physics step
    peer.answer()
    nxt = peer.next_sensor()
    assert nxt.time_usec == last.time_usec + PERIOD_US
    c = r.server.counters
    assert c["lockstep_steps"] + c["free_run_steps"] == quiet_sim.counters["steps"] and c["lockstep_timeouts"] == 0
    assert c["lockstep_steps"] <= quiet_sim.counters["actuator_messages"]
    # ground truth on request, acknowledged, at 200 Hz (5000 us)
    assert any(a.command == 511 and a.result == 0 for a in peer.acks)
    assert 1 <= len(peer.heartbeats) <= 2                   # the simulator's own, once a simulated second
    truth_t = np.array([m.time_usec for m in peer.truth])
    assert len(truth_t) > 100 and np.all(np.diff(truth_t) >= 5000 - PERIOD_US)
    peer.close()


def test_at_rest_on_the_ground_units_and_frames(running):
    """With PX4-like noise: accel ~ (0, 0, -g) FRD, gyro ~ 0, ISA pressure at home, a 3-D GPS fix at home."""
    sim = Px4Simulator(VEHICLE, Px4SimConfig(seed=4))
    r = running(sim)
    peer = Px4Peer(r.port)
    peer.boot()
    peer.fly(250)                                  # 1 s disarmed on the ground
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in peer.sensors])
    gyro = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in peer.sensors])
    assert acc.mean(axis=0) == pytest.approx([0.0, 0.0, -VEHICLE.gravity_m_s2], abs=0.6)   # 3 sigma turn-on bias
    assert np.abs(gyro.mean(axis=0)).max() < 0.03
    baro = [m for m in peer.sensors if m.fields_updated & BARO_BITS == BARO_BITS]
    assert 45 <= len(baro) <= 55                                                            # 50 Hz
    assert sum(1 for m in peer.sensors if m.fields_updated & MAG_BITS == MAG_BITS) == 100     # 100 Hz
    z_cm = -sim.state.quad_position[2]                                                      # CoM above the ground
    p_hpa = np.mean([m.abs_pressure for m in baro])
    assert p_hpa == pytest.approx(isa_pressure_pa(488.0 + z_cm) / 100.0, abs=0.01)
    assert np.mean([m.pressure_alt for m in baro]) == pytest.approx(488.0 + z_cm, abs=0.5)
    mag = np.array([[m.xmag, m.ymag, m.zmag] for m in peer.sensors]).mean(axis=0)
    assert np.linalg.norm(mag) == pytest.approx(0.483, rel=0.02) and mag[2] > 0 and mag[0] > 0
    assert len(peer.gps) == 10                                                              # 10 Hz
    for g in peer.gps:
        assert g.fix_type == 3 and g.satellites_visible >= 6 and g.eph <= 200
        n, e, d = PX4_DEFAULT_HOME.to_local(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)
        assert math.hypot(n, e) < 2.0 and abs(d + z_cm) < 3.0
    peer.close()


def test_climb_shows_in_gps_baro_and_ground_truth_which_match_the_plant(quiet_sim, running):
    """Hover-plus throttle, armed: the vehicle lifts off, the payload follows; GPS, baro and truth agree."""
    r = running(quiet_sim)
    peer = Px4Peer(r.port)
    peer.boot(armed=True)
    u = hover_output(VEHICLE) + 0.03
    peer.fly(750, controls=(u, u, u, u), armed=True)          # 3 s
    while True:                                                # a sample that carries ground truth (200 Hz)
        last = peer.next_sensor()                              # physics now waits for our answer
        peer.drain()
        if peer.truth[-1].time_usec == last.time_usec:
            break
        peer.answer((u, u, u, u), armed=True)
    s = quiet_sim.state
    climb = -s.quad_position[2] - 0.3
    assert climb > 1.5
    assert quiet_sim.plant.ground_clearance_m()[1] > 0.05      # the payload lifted off
    # ground truth = the plant, at the same instant
    gt = peer.truth[-1]
    n, e, d = PX4_DEFAULT_HOME.to_local(gt.lat * 1e-7, gt.lon * 1e-7, gt.alt * 1e-3)
    assert [n, e, d] == pytest.approx(list(s.quad_position), abs=2e-3)
    assert np.array(gt.attitude_quaternion) == pytest.approx(s.quad_quaternion, abs=1e-6)
    assert [gt.vx, gt.vy, gt.vz] == pytest.approx(list(s.quad_velocity * 100), abs=1.0)
    assert [gt.rollspeed, gt.pitchspeed, gt.yawspeed] == pytest.approx(list(s.quad_body_rate), abs=1e-6)
    # the three altitude sources agree on the climb
    g0, g1 = peer.gps[0], peer.gps[-1]
    gps_climb = (g1.alt - g0.alt) * 1e-3
    baro = [m for m in peer.sensors if m.fields_updated & BARO_BITS == BARO_BITS]
    baro_climb = baro[-1].pressure_alt - baro[0].pressure_alt
    truth_climb = (peer.truth[-1].alt - peer.truth[0].alt) * 1e-3
    assert gps_climb == pytest.approx(truth_climb, abs=0.15)
    assert baro_climb == pytest.approx(truth_climb, abs=0.15)
    assert truth_climb == pytest.approx(climb, abs=0.15)
    assert g1.vd < -10                                        # climbing [cm/s], NED
    peer.close()


def test_free_fall_reads_zero_specific_force(running):
    """Disarmed in the air (rotors stopped): the accelerometer reads ~0, as in free fall."""
    sim = Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))
    sim.plant.reset(quad_position=(0.0, 0.0, -200.0))
    sim.plant.motors_stopped = True
    r = running(sim)
    peer = Px4Peer(r.port)
    peer.boot()
    peer.fly(200)
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in peer.sensors[50:]])   # after the cable's short transient
    assert np.abs(acc).max() < 0.3
    assert peer.truth[-1].vz > 500                             # falling [cm/s]
    peer.close()


# ------------------------------------------------------------------ robustness
def test_disconnect_and_reconnect(quiet_sim, running):
    """PX4 restarting: the second connection continues from the same state and clock, lockstep again."""
    r = running(quiet_sim)
    p1 = Px4Peer(r.port)
    p1.boot()
    p1.fly(100)
    t1 = p1.sensors[-1].time_usec
    p1.close()
    assert r.wait(lambda: not r.server.connected)
    p2 = Px4Peer(r.port)
    p2.boot()
    assert p2.fly(100) == 100
    t2 = np.array([m.time_usec for m in p2.sensors])
    assert t2[0] == t1 + PERIOD_US and np.all(np.diff(t2) == PERIOD_US)   # PX4's clock continues
    assert r.server.counters["connections"] == 2 and r.server.counters["disconnects"] == 1
    p2.close()


def test_bad_input_nonfinite_controls_garbage_and_a_second_client(quiet_sim, running):
    """NaN controls are rejected (counted, last controls kept, lockstep released); garbage is skipped; a
    second client is refused while PX4 is connected."""
    r = running(quiet_sim)
    peer = Px4Peer(r.port)
    peer.boot(armed=True)
    u = hover_output(VEHICLE)
    peer.fly(50, controls=(u, u, u, u), armed=True)
    rpm = quiet_sim.rpm_cmd.copy()
    peer.next_sensor()
    peer.send_nan_controls()
    assert peer.next_sensor() is not None                      # PX4 answered: physics moved on
    assert quiet_sim.counters["nonfinite_controls"] == 1
    assert np.array_equal(quiet_sim.rpm_cmd, rpm)
    peer.conn.write(b"\xfe\x09garbage-not-mavlink\xfd\x01\x02\x03" * 20)
    peer.answer((u, u, u, u), armed=True)
    assert peer.fly(20, controls=(u, u, u, u), armed=True) == 20
    assert r.server.counters["bad_data"] > 0
    assert r.server.counters["lockstep_timeouts"] <= 1       # the answer the garbage swallowed, if any
    intruder = Px4Peer(r.port)
    assert r.wait(lambda: r.server.counters["rejected_clients"] == 1)
    assert r.wait(intruder.simulator_closed)                        # closed at once, nothing sent to it
    intruder.close()
    assert peer.fly(20, controls=(u, u, u, u), armed=True) == 20
    assert quiet_sim.counters["plant_errors"] == 0
    peer.close()


def test_home_and_geo_reference_are_px4s():
    """The default home is PX4 SITL's (PX4_HOME_LAT/LON/ALT)."""
    assert PX4_DEFAULT_HOME == GeoReference(47.397742, 8.545594, 488.0)


def test_boot_on_ground_arm_take_off_with_the_payload_and_land(quiet_sim, running):
    """A PX4-like vertical profile from the ground: the payload lifts off once the cable is taut, both land."""
    r = running(quiet_sim)
    peer = Px4Peer(r.port)
    peer.boot()
    peer.fly(125)                                                   # 0.5 s disarmed on the ground
    assert quiet_sim.plant.motors_stopped and quiet_sim.on_ground
    grid = np.linspace(0.0, 1.0, 2001)
    thrust = rotor_thrust_N(VEHICLE, grid)
    m, g = VEHICLE.total_mass_kg, VEHICLE.gravity_m_s2
    h0 = -quiet_sim.state.quad_position[2]
    t_arm = peer.clock_us * 1e-6
    lifted = [False]

    def h_ref(t):       # climb 1 m/s to 2 m above the start, hold, descend 0.6 m/s into the ground
        t -= t_arm
        return min(1.0 * t, 2.0) if t < 3.5 else 2.0 - 0.6 * (t - 3.5)

    def controls(msg):
        gt = peer.truth[-1] if peer.truth else None
        if gt is None:
            return (0.0,) * 4
        h = gt.alt * 1e-3 - 488.0 - h0
        hdot = -gt.vz * 0.01
        t = msg.time_usec * 1e-6
        href, vref = h_ref(t), (h_ref(t + 0.01) - h_ref(t)) / 0.01
        acc = 4.0 * (href - h) + 3.0 * (vref - hdot)
        per_motor = max(0.0, m * (g + acc) / 4.0)
        if quiet_sim.plant.ground_clearance_m()[1] > 0.02:
            lifted[0] = True
        return (float(np.interp(per_motor, thrust, grid)),) * 4

    peer.fly(int(8.0 * 250), controls=controls, armed=True)        # 8 s profile
    assert lifted[0]                                                # the payload left the ground
    peer.fly(250)                                                   # disarm: rotors stop
    s = quiet_sim.state
    assert quiet_sim.plant.motors_stopped and quiet_sim.on_ground
    assert quiet_sim.plant.ground_clearance_m()[1] < 1e-3           # payload back on the ground
    assert np.linalg.norm(s.quad_velocity) < 0.05 and np.linalg.norm(s.payload_velocity) < 0.05
    last = peer.sensors[-1]
    assert [last.xacc, last.yacc, last.zacc] == pytest.approx([0.0, 0.0, -g], abs=0.05)
    peer.close()


def test_a_plant_failure_restarts_on_the_ground_without_turning_back_the_clock(quiet_sim):
    """A diverged plant is counted and restarted at home on the ground; time_usec keeps rising."""
    quiet_sim.step()
    t = quiet_sim.time_usec
    quiet_sim.plant.set_state(quad_body_rate=(1e300, 1e300, 0.0))      # overflows: non-finite state
    quiet_sim.step()
    assert quiet_sim.counters["plant_errors"] == 1 and quiet_sim.time_usec == t + PERIOD_US
    assert quiet_sim.on_ground and np.all(np.isfinite(quiet_sim.state.quad_velocity))
    quiet_sim.step()
    assert quiet_sim.plant.time_s == pytest.approx((quiet_sim.time_usec - PERIOD_US) * 1e-6)


def test_magnetometer_and_accelerometer_are_resolved_in_the_body_frame():
    """Nose east (yaw 90 deg): the field's north component appears on -y_body, east on +x_body; a 1 g upward
    acceleration doubles the specific force on -z_body."""
    from companion.frames import euler_to_rotation
    from sim_bridge.px4_sim.hil_sensors import HilSensorModel, earth_field_ned_gauss, specific_force_frd
    model = HilSensorModel(HilSensorConfig(noise=False))
    m_ned = earth_field_ned_gauss(3.0, 63.5, 0.483)
    r = euler_to_rotation(0.0, 0.0, math.pi / 2)
    s = model.sample(0, r, specific_force_frd(r, [0.0, 0.0, -9.81], 9.81), [0.0, 0.0, 0.0], 488.0)
    dither = model.config.dither_mag_gauss                          # noise-free: only the +- dither
    assert s.mag_gauss == pytest.approx([m_ned[1], -m_ned[0], m_ned[2]], abs=dither * 1.001)
    assert s.accel_m_s2 == pytest.approx([0.0, 0.0, -2 * 9.81])
    assert s.abs_pressure_hpa == pytest.approx(isa_pressure_pa(488.0) / 100.0, abs=1e-3)
    assert s.pressure_alt_m == pytest.approx(488.0, abs=0.01) and s.temperature_c == pytest.approx(15.0 - 0.0065 * 488.0)


def test_noise_free_mag_and_baro_change_every_sample_by_more_than_px4s_stale_threshold():
    """--no-noise: PX4's DataValidator counts |value - previous| < 1e-6 as equal and flags STALE; the dither
    moves every mag axis by 2e-5 gauss and the pressure by 0.1 Pa per sample, alternating around the truth."""
    from sim_bridge.px4_sim.hil_sensors import HilSensorModel
    c = HilSensorConfig(noise=False)
    model = HilSensorModel(c)
    samples = [model.sample(k, np.eye(3), [0.0, 0.0, -9.81], [0.0, 0.0, 0.0], 488.0) for k in range(0, 250)]
    mags = np.array([s.mag_gauss for s in samples if s.fields_updated & MAG_BITS])
    baros = np.array([s.abs_pressure_hpa for s in samples if s.fields_updated & BARO_BITS == BARO_BITS]) * 100.0
    assert len(mags) == 100 and len(baros) == 50
    for series in (mags, baros[:, None]):
        step = np.abs(np.diff(np.float32(series), axis=0))        # as float32, as HIL_SENSOR carries them
        assert step.min() > 1e-6
    assert np.abs(np.diff(mags, axis=0)).max() == pytest.approx(2 * c.dither_mag_gauss)
    assert baros.mean() == pytest.approx(isa_pressure_pa(488.0), abs=1e-9 + c.dither_baro_pa / 25)


def test_sitl_outputs_scale_1000_2000_us_and_hitl_outputs_the_esc_range():
    """PX4 SITL's simulated PWM is always 1000-2000 us (PWMSim, no PWM_MAIN_MIN/MAXn in SITL): with an ESC
    calibrated to 1100-1900 us, u = 0.25 is 1250 us in SITL but 1300 us in HITL (the flight controller's
    PWM_MAIN_MIN/MAX = the ESC range); below the ESC's minimum the ESC saturates. The exported thrust model
    follows the target, so PX4's hover thrust maps to each target's own hover output."""
    from companion.control.allocation import rpm_from_pwm
    from sim_bridge.px4_sim.params_file import px4_parameters
    esc = VEHICLE.replace(pwm_min_us=1100.0, pwm_max_us=1900.0)
    rpm = lambda pwm: rpm_from_pwm(pwm, esc.pwm_coefficients)
    assert rpm_from_controls([0.25] * 4, esc, "sitl")[0] == pytest.approx(rpm(1250.0))
    assert rpm_from_controls([0.25] * 4, esc, "hitl")[0] == pytest.approx(rpm(1300.0))
    assert rpm_from_controls([0.05] * 4, esc, "sitl")[0] == pytest.approx(rpm(1100.0))     # ESC minimum
    assert rpm_from_controls([0.97] * 4, esc, "sitl")[0] == pytest.approx(rpm(1900.0))     # ESC maximum
    for target in ("sitl", "hitl"):
        u_h = hover_output(esc, target)
        assert 4 * rotor_thrust_N(esc, u_h, target)[0] == pytest.approx(esc.total_mass_kg * esc.gravity_m_s2)
        p = {n: v for n, v, _ in px4_parameters(esc, target)}
        f, t = p["THR_MDL_FAC"], p["MPC_THR_HOVER"]
        assert (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * t)) / (2 * f) == pytest.approx(u_h, abs=1e-6)
    assert hover_output(esc, "sitl") != pytest.approx(hover_output(esc, "hitl"), abs=1e-3)
    sim = Px4Simulator(esc, Px4SimConfig(target="sitl"))
    assert sim.config.target == "sitl"
    with pytest.raises(ValueError):
        Px4SimConfig(target="gazebo")


def test_px4_sim_target_defaults_to_hitl_over_serial():
    import argparse

    from sim_bridge.px4_sim.command import add_arguments, build
    p = argparse.ArgumentParser()
    add_arguments(p)
    assert build(p.parse_args([]))[1].target == "sitl"
    assert build(p.parse_args(["--serial", "/dev/ttyACM0:921600"]))[1].target == "hitl"
    assert build(p.parse_args(["--serial", "/dev/ttyACM0:921600", "--target", "sitl"]))[1].target == "sitl"


def test_px4_without_lockstep_gets_real_time_physics_and_a_camera_in_its_clock(quiet_sim):
    """flags bit 0 clear (a build without the lockstep scheduler): sensors flow without waiting for answers, and
    the camera's LANDING_TARGET is stamped in PX4's own clock (here 5000 s ahead of px4-sim's) within 20 ms."""
    from pymavlink.dialects.v20 import common as mavlink2
    run = Running(quiet_sim)
    try:
        peer = Px4Peer(run.port)
        peer.boot()
        offset_us = 5_000_000_000
        for _ in range(20):       # PX4 on its own clock: time_usec = its clock, flags 0 (no lockstep)
            assert peer.next_sensor() is not None
            peer.conn.mav.hil_actuator_controls_send(peer.clock_us + offset_us, [0.0] * 16, 1, 0)
        n = sum(peer.next_sensor(2.0) is not None for _ in range(25))    # no answers at all now
        assert n == 25 and run.server.counters["lockstep_steps"] == 0
        assert run.server.counters["real_time_steps"] >= 25
        assert abs(quiet_sim.px4_clock_offset_us - offset_us) < 20_000
        peer.close()
    finally:
        run.close()
    quiet_sim.camera.reset()                     # the server is stopped: step the simulator here
    m = None
    while m is None:
        quiet_sim.step()
        m = quiet_sim.camera_message(mavlink2.MAVLink(None))
    assert m.time_usec == quiet_sim.time_usec + quiet_sim.px4_clock_offset_us
