"""A small, bounded, seeded run of the MAVLink fuzz harness (tools/fuzz_mavlink.py).

Every message type the vehicle and the companion parse gets hostile but well-framed
frames (NaN/inf/extreme fields) and byte-mutated frames followed by a valid canary:
no exception escapes the parser, no handler raises, the canary after each mutated
frame is always delivered (stream and datagram), a NaN/inf field never replaces the
companion's last good state, and the vehicle's state stays finite."""
from tools.fuzz_mavlink import parsed_message_types, run_fuzz


def test_parsed_message_types_cover_both_sides():
    names = set(parsed_message_types())
    # vehicle side (commands, setpoints, parameters) and companion side (telemetry)
    assert {"COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET",
            "PARAM_SET", "PING", "TIMESYNC"} <= names
    assert {"HEARTBEAT", "ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "LANDING_TARGET",
            "COMMAND_ACK", "STATUSTEXT", "DEBUG_VECT"} <= names


def test_bounded_fuzz_run_has_no_findings():
    rep = run_fuzz(cases=1500, seed=20)
    assert rep.semantic_frames > 1000 and rep.framing_cases == 1500
    assert rep.findings == 0, "\n".join(rep.lines())
