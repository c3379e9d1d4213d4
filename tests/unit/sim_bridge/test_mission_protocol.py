"""The mission protocol state machine (sim_bridge.vehicle.mission) against PX4's mavlink_mission.cpp rules.

Pure, in-process: messages are packed and parsed with pymavlink as a client
would send them, and the replies are checked field by field.
"""
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.vehicle.mission import (
    FENCE, MISSION, PROTOCOL_TIMEOUT_S, RALLY, RETRY_TIMEOUT_S, MissionItem, MissionProtocol, check_item,
)

M = mavlink2
_client = M.MAVLink(None, srcSystem=255, srcComponent=190)
_other = M.MAVLink(None, srcSystem=42, srcComponent=1)
_parser = M.MAVLink(None)
HOME = (473977420, 85455940)


def wire(msg, mav=_client):
    """Pack with the client's ids and parse back, as the vehicle receives it."""
    return _parser.decode(bytearray(msg.pack(mav)))


def item(seq, cmd=M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=HOME[0], y=HOME[1], z=10.0,
         p=(0.0, 0.0, 0.0, math.nan), mtype=MISSION, current=0, mav=_client):
    return wire(mav.mission_item_int_encode(1, 1, seq, frame, cmd, current, 1, *p, x + seq * 100, y, z, mtype), mav)


def upload(proto, items, mtype=MISSION, t=0.0):
    out = proto.handle(wire(_client.mission_count_encode(1, 1, len(items), mtype)), t)
    for it in items:
        assert [r.name for r in out] == ["MISSION_REQUEST_INT"] and out[0].fields["seq"] == it.seq
        out = proto.handle(it, t)
    return out


def test_upload_download_and_clear_round_trip():
    p = MissionProtocol()
    items = [item(0, M.MAV_CMD_NAV_TAKEOFF), item(1), item(2, M.MAV_CMD_NAV_LAND)]
    out = upload(p, items)
    assert [(r.name, r.fields["type"]) for r in out] == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)]
    assert out[0].fields["target_system"] == 255 and out[0].fields["target_component"] == 190
    assert [it.command for it in p.plans[MISSION]] == [M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT,
                                                       M.MAV_CMD_NAV_LAND]
    assert p.changed == [MISSION]
    # download
    out = p.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 1.0)
    assert out[0].name == "MISSION_COUNT" and out[0].fields["count"] == 3
    for s in range(3):
        out = p.handle(wire(_client.mission_request_int_encode(1, 1, s, MISSION)), 1.0)
        f = out[0].fields
        assert out[0].name == "MISSION_ITEM_INT" and f["seq"] == s and f["x"] == HOME[0] + 100 * s
        assert f["current"] == (1 if s == 0 else 0) and f["z"] == 10.0
    assert p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, MISSION)), 1.0) == []
    assert p.state == p.IDLE
    # clear
    out = p.handle(wire(_client.mission_clear_all_encode(1, 1, MISSION)), 2.0)
    assert out[0].fields["type"] == M.MAV_MISSION_ACCEPTED and p.plans[MISSION] == ()


def test_geofence_and_rally_are_separate_plans_and_clear_all_clears_every_type():
    p = MissionProtocol()
    fence = [item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL_INT, z=0.0,
                  p=(4.0, 0, 0, 0), mtype=FENCE) for k in range(4)]
    assert upload(p, fence, FENCE)[0].fields["type"] == M.MAV_MISSION_ACCEPTED
    rally = [item(0, M.MAV_CMD_NAV_RALLY_POINT, mtype=RALLY)]
    assert upload(p, rally, RALLY)[0].fields["type"] == M.MAV_MISSION_ACCEPTED
    assert len(p.plans[FENCE]) == 4 and len(p.plans[RALLY]) == 1 and p.plans[MISSION] == ()
    out = p.handle(wire(_client.mission_request_list_encode(1, 1, FENCE)), 0.0)
    assert out[0].fields["count"] == 4 and out[0].fields["mission_type"] == FENCE
    p.handle(wire(_client.mission_ack_encode(1, 1, 0, FENCE)), 0.0)
    out = p.handle(wire(_client.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL)), 0.0)
    assert out[0].fields["type"] == M.MAV_MISSION_ACCEPTED
    assert all(p.plans[t] == () for t in (MISSION, FENCE, RALLY))


def test_count_zero_clears_too_many_is_no_space_and_a_fence_polygon_needs_three_vertices():
    p = MissionProtocol()
    upload(p, [item(0)])
    out = p.handle(wire(_client.mission_count_encode(1, 1, 0, MISSION)), 0.0)
    assert out[0].fields["type"] == M.MAV_MISSION_ACCEPTED and p.plans[MISSION] == ()
    out = p.handle(wire(_client.mission_count_encode(1, 1, 65, FENCE)), 0.0)
    assert out[0].fields["type"] == M.MAV_MISSION_NO_SPACE
    bad = [item(0, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, p=(2.0, 0, 0, 0), mtype=FENCE)]
    assert upload(p, bad, FENCE)[-1].fields["type"] == M.MAV_MISSION_ERROR
    assert p.plans[FENCE] == () and p.state == p.IDLE


V_IN = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
C_IN = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION


@pytest.mark.parametrize("plan, result", [
    ([(V_IN, 3.0, 0), (V_IN, 3.0, 1)], M.MAV_MISSION_ERROR),                  # 3 vertices declared, 2 sent
    ([(V_IN, 3.0, 0), (V_IN, 3.0, 0), (V_IN, 3.0, 0)], M.MAV_MISSION_ERROR),  # identical vertices
    ([(V_IN, 3.0, 0), (V_IN, 4.0, 1), (V_IN, 3.0, 2)], M.MAV_MISSION_ERROR),  # counts disagree
    ([(C_IN, math.nan, 0)], M.MAV_MISSION_INVALID_PARAM1),                     # NaN radius
    ([(C_IN, -5.0, 0)], M.MAV_MISSION_INVALID_PARAM1),                         # negative radius
])
def test_broken_geofences_are_refused_on_upload(plan, result):
    """Broken geofences were once ACCEPTED; the whole plan is checked when its last item arrives."""
    p = MissionProtocol()
    items = [item(k, cmd, p=(p1, 0, 0, 0), mtype=FENCE) for k, (cmd, p1, off) in enumerate(plan)]
    items = [wire(_client.mission_item_int_encode(1, 1, k, it.frame, it.command, 0, 1, it.param1, 0, 0, 0,
                                                  HOME[0] + 100 * plan[k][2], HOME[1], 10.0, FENCE))
             for k, it in enumerate(items)]
    out = upload(p, items, FENCE)
    assert out[-1].fields["type"] == result and p.plans[FENCE] == ()
    good = [wire(_client.mission_item_int_encode(1, 1, k, M.MAV_FRAME_GLOBAL_INT, V_IN, 0, 1, 3.0, 0, 0, 0,
                                                 HOME[0] + dx, HOME[1] + dy, 0.0, FENCE))
            for k, (dx, dy) in enumerate(((0, 0), (1000, 0), (0, 1000)))]
    assert upload(p, good, FENCE)[-1].fields["type"] == M.MAV_MISSION_ACCEPTED and len(p.plans[FENCE]) == 3


@pytest.mark.parametrize("kw, result", [
    ({"cmd": M.MAV_CMD_DO_SET_ROI_LOCATION + 1000}, M.MAV_MISSION_UNSUPPORTED),
    ({"frame": M.MAV_FRAME_LOCAL_NED}, M.MAV_MISSION_UNSUPPORTED_FRAME),
    ({"x": 950_000_000}, M.MAV_MISSION_INVALID_PARAM5_X),
    ({"y": -1_900_000_000}, M.MAV_MISSION_INVALID_PARAM6_Y),
    ({"z": math.inf}, M.MAV_MISSION_INVALID_PARAM7),
    ({"z": math.nan}, M.MAV_MISSION_INVALID_PARAM7),
    ({"z": 1e30}, M.MAV_MISSION_INVALID_PARAM7),                        # was once flown toward
    ({"p": (math.inf, 0, 0, 0)}, M.MAV_MISSION_INVALID_PARAM1),
    ({"p": (0, 0, 0, -math.inf)}, M.MAV_MISSION_INVALID_PARAM4),
    ({"cmd": M.MAV_CMD_NAV_RALLY_POINT}, M.MAV_MISSION_ERROR),           # rally point in a mission
])
def test_invalid_items_are_refused_with_the_field_and_the_old_plan_stays(kw, result):
    p = MissionProtocol()
    upload(p, [item(0), item(1)])
    old = p.plans[MISSION]
    bad = item(1, **kw)
    out = upload(p, [item(0), bad])
    assert [(r.name, r.fields.get("type")) for r in out if r.name == "MISSION_ACK"] == [("MISSION_ACK", result)]
    assert p.plans[MISSION] == old and p.state == p.IDLE
    assert check_item(MissionItem.from_msg(bad), MISSION) == result


def test_nan_params_are_unset_not_invalid():
    assert check_item(MissionItem.from_msg(item(0, p=(math.nan,) * 4)), MISSION) == M.MAV_MISSION_ACCEPTED


def test_wrong_seq_is_ignored_lost_requests_are_repeated_and_silence_times_out():
    p = MissionProtocol()
    out = p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    assert out[0].fields["seq"] == 0
    assert p.handle(item(1), 0.1) == []                     # not the expected seq: ignored
    assert p.poll(0.1) == []
    out = p.poll(RETRY_TIMEOUT_S + 0.01)                    # request again after the retry timeout
    assert out[0].name == "MISSION_REQUEST_INT" and out[0].fields["seq"] == 0
    out = p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.3)   # count again: request again
    assert out[0].fields["seq"] == 0
    assert p.handle(item(0), 0.4)[0].fields["seq"] == 1
    t = 0.4
    while p.state == p.GETLIST and t < 10:
        t += 0.3
        out = p.poll(t)
    assert p.state == p.IDLE and out[0].name == "STATUSTEXT" and t > 0.4 + PROTOCOL_TIMEOUT_S
    assert p.plans[MISSION] == () and p.counters["timeouts"] == 1


def test_only_one_partner_at_a_time_and_other_targets_are_ignored():
    p = MissionProtocol()
    p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    out = p.handle(wire(_other.mission_count_encode(1, 1, 1, MISSION), _other), 0.0)
    assert out[0].fields["type"] == M.MAV_MISSION_ERROR and out[0].fields["target_system"] == 42
    assert p.handle(wire(_client.mission_request_list_encode(7, 1, MISSION)), 0.0) == []


def test_float_mission_item_download_and_upload():
    p = MissionProtocol()
    out = p.handle(wire(_client.mission_count_encode(1, 1, 1, MISSION)), 0.0)
    fl = wire(_client.mission_item_encode(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                          0, 0, 0, math.nan, 47.3977420, 8.5455940, 12.0, MISSION))
    out = p.handle(fl, 0.0)
    assert out[0].fields["type"] == M.MAV_MISSION_ACCEPTED
    # float32 degrees carry ~7 digits: 47.397742 arrives 1.2e-6 deg (0.13 m) off, the reason for MISSION_ITEM_INT
    assert p.plans[MISSION][0].x == pytest.approx(HOME[0], abs=20) and p.plans[MISSION][0].y == pytest.approx(HOME[1], abs=20)
    p.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 0.0)
    out = p.handle(wire(_client.mission_request_encode(1, 1, 0, MISSION)), 0.0)
    assert out[0].name == "MISSION_ITEM" and out[0].fields["x"] == pytest.approx(47.397742)
    assert out[0].fields["frame"] == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
