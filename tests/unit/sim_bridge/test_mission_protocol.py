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


# -- item checks on their bounds ---------------------------------------------------------------------
def _float_item(seq, lat, lon, z=10.0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
    return wire(_client.mission_item_encode(1, 1, seq, frame, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan,
                                            lat, lon, z, MISSION))


@pytest.mark.parametrize("lat, lon, result", [
    (math.nan, 8.5, M.MAV_MISSION_INVALID_PARAM5_X),        # a NaN latitude is refused, not a crash
    (47.4, math.nan, M.MAV_MISSION_INVALID_PARAM6_Y),
    (math.inf, 8.5, M.MAV_MISSION_INVALID_PARAM5_X),
    (2000.0, 8.5, M.MAV_MISSION_INVALID_PARAM5_X),          # beyond +-90 deg, however far
    (47.4, -2000.0, M.MAV_MISSION_INVALID_PARAM6_Y),
    (90.0, -180.0, M.MAV_MISSION_ACCEPTED),                 # the poles and the antimeridian are in range
])
def test_float_items_with_non_finite_or_out_of_range_position_are_refused(lat, lon, result):
    p = MissionProtocol()
    out = upload(p, [_float_item(0, lat, lon)])
    assert [(r.name, r.fields.get("type")) for r in out if r.name == "MISSION_ACK"] == [("MISSION_ACK", result)]
    assert p.state == p.IDLE and len(p.plans[MISSION]) == (1 if result == M.MAV_MISSION_ACCEPTED else 0)


@pytest.mark.parametrize("z, result", [
    (10_000.0, M.MAV_MISSION_ACCEPTED), (-10_000.0, M.MAV_MISSION_ACCEPTED),     # |z| <= 1e4 m is carried
    (10_100.0, M.MAV_MISSION_INVALID_PARAM7), (-10_100.0, M.MAV_MISSION_INVALID_PARAM7),
])
def test_global_altitude_bound_is_ten_km_on_both_sides(z, result):
    assert check_item(MissionItem.from_msg(item(0, z=z)), MISSION) == result


@pytest.mark.parametrize("vertex_count, result", [
    (2.0, M.MAV_MISSION_ERROR), (2.4, M.MAV_MISSION_ERROR),             # fewer than 3 vertices
    (2.6, M.MAV_MISSION_ACCEPTED), (3.0, M.MAV_MISSION_ACCEPTED),        # rounds to 3
])
def test_polygon_vertex_needs_a_vertex_count_of_three_in_a_geofence(vertex_count, result):
    for cmd in (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
        it = MissionItem.from_msg(item(0, cmd, frame=M.MAV_FRAME_GLOBAL_INT, p=(vertex_count, 0, 0, 0), mtype=FENCE))
        assert check_item(it, FENCE) == result
    # circles and rally points take no vertex count
    circle = item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, p=(vertex_count, 0, 0, 0), mtype=FENCE)
    assert check_item(MissionItem.from_msg(circle), FENCE) == M.MAV_MISSION_ACCEPTED
    rally = item(0, M.MAV_CMD_NAV_RALLY_POINT, p=(vertex_count, 0, 0, 0), mtype=RALLY)
    assert check_item(MissionItem.from_msg(rally), RALLY) == M.MAV_MISSION_ACCEPTED


def test_a_two_vertex_polygon_is_refused_at_its_first_item():
    """The item check refuses vertex_count < 3 as the item arrives: no further item is requested."""
    p = MissionProtocol()
    p.handle(wire(_client.mission_count_encode(1, 1, 2, FENCE)), 0.0)
    bad = item(0, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL_INT, p=(2.0, 0, 0, 0),
               mtype=FENCE)
    out = p.handle(bad, 0.0)
    assert [r.name for r in out] == ["STATUSTEXT", "MISSION_ACK"] and out[1].fields["type"] == M.MAV_MISSION_ERROR
    assert out[1].fields["mission_type"] == FENCE and p.state == p.IDLE and p.plans[FENCE] == ()


def _fence_upload(p, plan):
    """plan: (command, param1, dx) per item, x = HOME + dx, distinct y per item."""
    items = [wire(_client.mission_item_int_encode(1, 1, k, M.MAV_FRAME_GLOBAL_INT, cmd, 0, 1, p1, 0, 0, 0,
                                                  HOME[0] + dx, HOME[1] + 1000 * k, 0.0, FENCE))
             for k, (cmd, p1, dx) in enumerate(plan)]
    return upload(p, items, FENCE)[-1].fields["type"]


def test_polygon_with_fewer_vertices_than_declared_is_refused_even_if_distinct():
    p = MissionProtocol()
    assert _fence_upload(p, [(V_IN, 4.0, 0), (V_IN, 4.0, 1000), (V_IN, 4.0, 2000)]) == M.MAV_MISSION_ERROR
    assert p.plans[FENCE] == ()
    assert _fence_upload(p, [(V_IN, 4.0, 0), (V_IN, 4.0, 1000), (V_IN, 4.0, 2000), (V_IN, 4.0, 3000)]) \
        == M.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("radius, result", [
    (0.0, M.MAV_MISSION_INVALID_PARAM1),          # a circle of radius 0 encloses nothing
    (1e-3, M.MAV_MISSION_ACCEPTED), (50.0, M.MAV_MISSION_ACCEPTED),
])
def test_circle_fence_radius_must_be_positive(radius, result):
    p = MissionProtocol()
    assert _fence_upload(p, [(C_IN, radius, 0)]) == result
    assert len(p.plans[FENCE]) == (1 if result == M.MAV_MISSION_ACCEPTED else 0)


# -- upload transitions ------------------------------------------------------------------------------
def test_a_fresh_protocol_is_idle_with_no_plans_and_item_zero_current():
    p = MissionProtocol()
    assert p.state == p.IDLE and p.current_seq == 0 and p.changed == []
    assert all(p.plans[t] == () for t in (MISSION, FENCE, RALLY))
    assert p.set_current(0) is False                 # no mission: no item to make current


def test_upload_requests_every_item_of_the_partner_and_stores_the_plan_only_at_the_last():
    p = MissionProtocol()
    upload(p, [item(0)])
    old = p.plans[MISSION]
    out = p.handle(wire(_client.mission_count_encode(1, 1, 3, MISSION)), 0.0)
    for s in range(3):
        assert [r.name for r in out] == ["MISSION_REQUEST_INT"]
        assert out[0].fields == {"target_system": 255, "target_component": 190, "seq": s, "mission_type": MISSION}
        assert p.state == p.GETLIST and p.plans[MISSION] == old          # not replaced before the last item
        out = p.handle(item(s), 0.0)
    assert [(r.name, r.fields["type"]) for r in out] == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)]
    assert p.state == p.IDLE and len(p.plans[MISSION]) == 3 and p.counters["uploads"] == 2


def test_the_last_item_repeated_after_a_lost_ack_is_acked_again_any_other_is_no_transfer():
    p = MissionProtocol()
    upload(p, [item(0), item(1)])
    plan, uploads = p.plans[MISSION], p.counters["uploads"]
    out = p.handle(item(1), 1.0)                     # our final ACK was lost: the partner repeats the last item
    assert [(r.name, r.fields["type"]) for r in out] == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)]
    out = p.handle(item(0), 1.0)                     # an earlier item outside a transfer
    assert [r.name for r in out] == ["STATUSTEXT", "MISSION_ACK"] and out[1].fields["type"] == M.MAV_MISSION_ERROR
    assert "No transfer" in out[0].fields["text"]
    assert p.plans[MISSION] == plan and p.counters["uploads"] == uploads and p.state == p.IDLE
    cleared = MissionProtocol()                      # the partner cleared the plan (count 0): no transfer either
    cleared.handle(wire(_client.mission_count_encode(1, 1, 0, MISSION)), 0.0)
    out = cleared.handle(item(0), 0.0)
    assert [r.name for r in out] == ["STATUSTEXT", "MISSION_ACK"] and out[1].fields["type"] == M.MAV_MISSION_ERROR


def test_items_of_another_partner_or_type_during_an_upload_are_refused():
    p = MissionProtocol()
    p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    out = p.handle(item(0, mav=_other), 0.0)
    assert [r.name for r in out] == ["STATUSTEXT"] and "partner id mismatch" in out[0].fields["text"]
    out = p.handle(item(0, mtype=FENCE, cmd=M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, p=(5.0, 0, 0, 0)), 0.0)
    assert out[0].name == "MISSION_ACK" and out[0].fields["type"] == M.MAV_MISSION_ERROR
    assert out[0].fields["mission_type"] == FENCE and p.state == p.GETLIST
    assert p.handle(item(0), 0.0)[0].fields["seq"] == 1      # the upload goes on


def test_busy_upload_refuses_a_second_count_and_a_download_refuses_items():
    p = MissionProtocol()
    p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    p.handle(item(0), 0.0)
    out = p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)   # seq 1 awaited: busy
    assert [r.name for r in out] == ["STATUSTEXT", "MISSION_ACK"] and out[1].fields["type"] == M.MAV_MISSION_ERROR
    assert p.state == p.GETLIST
    q = MissionProtocol()
    upload(q, [item(0)])
    q.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 0.0)
    out = q.handle(item(0), 0.0)
    assert [r.name for r in out] == ["STATUSTEXT", "MISSION_ACK"] and "Busy" in out[0].fields["text"]
    out = q.handle(wire(_client.mission_count_encode(1, 1, 1, MISSION)), 0.0)
    assert out[1].fields["type"] == M.MAV_MISSION_ERROR and q.state == q.SENDLIST


def test_unsupported_ack_switches_the_requests_to_the_float_form():
    """A partner that answers MISSION_REQUEST_INT with UNSUPPORTED is asked again with MISSION_REQUEST."""
    p = MissionProtocol()
    p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    out = p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_UNSUPPORTED, MISSION)), 0.1)
    assert [r.name for r in out] == ["MISSION_REQUEST"] and out[0].fields["seq"] == 0 and p.state == p.GETLIST
    out = p.handle(_float_item(0, 47.3977420, 8.5455940), 0.2)
    assert [r.name for r in out] == ["MISSION_REQUEST"] and out[0].fields["seq"] == 1
    out = p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_UNSUPPORTED, MISSION)), 0.3)
    assert [r.name for r in out] == ["MISSION_REQUEST_INT"] and out[0].fields["seq"] == 1   # and back
    assert p.handle(item(1), 0.4)[0].fields["type"] == M.MAV_MISSION_ACCEPTED and len(p.plans[MISSION]) == 2


def test_cancelled_upload_keeps_the_old_plan_other_acks_do_not_end_it():
    p = MissionProtocol()
    upload(p, [item(0)])
    old = p.plans[MISSION]
    p.handle(wire(_client.mission_count_encode(1, 1, 3, MISSION)), 0.0)
    p.handle(item(0), 0.0)
    assert p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_ERROR, MISSION)), 0.0) == []
    assert p.state == p.GETLIST                                      # not a cancel: the upload goes on
    out = p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, MISSION)), 0.0)
    assert out == [] and p.state == p.IDLE and p.plans[MISSION] == old
    assert p.handle(wire(_client.mission_ack_encode(1, 1, 0, MISSION), _other), 0.0)[0].name == "STATUSTEXT"


def test_the_item_marked_current_becomes_the_current_item():
    p = MissionProtocol()
    upload(p, [item(0), item(1, current=1), item(2)])
    assert p.current_seq == 1
    p.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 0.0)
    cur = [p.handle(wire(_client.mission_request_int_encode(1, 1, s, MISSION)), 0.0)[0].fields["current"]
           for s in range(3)]
    assert cur == [0, 1, 0]
    p.handle(wire(_client.mission_ack_encode(1, 1, 0, MISSION)), 0.0)
    assert p.set_current(2) and p.current_seq == 2 and not p.set_current(3) and not p.set_current(-1)
    upload(p, [item(0), item(1)])                                    # a new mission without a mark: item 0
    assert p.current_seq == 0
    fence = [item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL_INT, z=0.0,
                  p=(3.0, 0, 0, 0), mtype=FENCE) for k in range(3)]
    upload(p, fence, FENCE)
    p.handle(wire(_client.mission_request_list_encode(1, 1, FENCE)), 0.0)
    assert p.handle(wire(_client.mission_request_int_encode(1, 1, 0, FENCE)), 0.0)[0].fields["current"] == 0


# -- download transitions ----------------------------------------------------------------------------
def _download_ready(n=3):
    p = MissionProtocol()
    upload(p, [item(k) for k in range(n)])
    out = p.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 1.0)
    assert out[0].fields == {"target_system": 255, "target_component": 190, "count": n, "mission_type": MISSION}
    return p


def _req(p, seq, t=1.0, mav=_client, mtype=MISSION, name="int"):
    enc = mav.mission_request_int_encode if name == "int" else mav.mission_request_encode
    return p.handle(wire(enc(1, 1, seq, mtype), mav), t)


def test_download_answers_the_current_or_previous_request_any_other_ends_it():
    p = _download_ready()
    out = _req(p, 0)
    assert out[0].fields["target_system"] == 255 and out[0].fields["target_component"] == 190
    assert _req(p, 0)[0].fields["seq"] == 0          # our item 0 was lost: asked again, answered again
    assert _req(p, 1)[0].fields["seq"] == 1          # the repeat did not skip item 1
    out = _req(p, 3)                                 # skips item 2: unexpected
    assert [r.name for r in out] == ["MISSION_ACK", "STATUSTEXT"] and out[0].fields["type"] == M.MAV_MISSION_ERROR
    assert "unexpected" in out[1].fields["text"] and p.state == p.IDLE


def test_download_past_the_last_item_is_an_error_and_the_last_item_is_answered_again():
    p = _download_ready()
    for s in range(3):
        assert _req(p, s)[0].fields["seq"] == s
    assert p.state == p.SENDLIST
    assert _req(p, 2)[0].fields["seq"] == 2          # the last item again (its reply was lost)
    out = _req(p, 3)                                 # there is no item 3
    assert [r.name for r in out] == ["MISSION_ACK", "STATUSTEXT"] and out[0].fields["type"] == M.MAV_MISSION_ERROR
    assert p.state == p.IDLE


def test_download_requests_of_another_partner_type_or_outside_a_transfer():
    p = _download_ready()
    out = _req(p, 0, mav=_other)
    assert [r.name for r in out] == ["STATUSTEXT"] and "partner id mismatch" in out[0].fields["text"]
    assert _req(p, 0, mtype=FENCE) == [] and p.state == p.SENDLIST      # another plan's request: ignored
    assert _req(p, 0)[0].fields["seq"] == 0
    p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, FENCE)), 1.0)
    assert p.state == p.SENDLIST                                        # an ACK of another plan does not end it
    p.handle(wire(_client.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, MISSION)), 1.0)
    assert p.state == p.IDLE and _req(p, 1) == []                       # outside a transfer: silently ignored
    q = MissionProtocol()
    q.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    out = _req(q, 0)
    assert [r.name for r in out] == ["STATUSTEXT"] and "Busy" in out[0].fields["text"] and q.state == q.GETLIST


def test_request_list_during_a_download_restarts_it_for_the_partner_only():
    p = _download_ready()
    _req(p, 0)
    out = p.handle(wire(_other.mission_request_list_encode(1, 1, MISSION), _other), 1.0)
    assert [r.name for r in out] == ["STATUSTEXT"] and "already active" in out[0].fields["text"]
    out = p.handle(wire(_client.mission_request_list_encode(1, 1, FENCE)), 1.0)     # another plan: also busy
    assert [r.name for r in out] == ["STATUSTEXT"]
    out = p.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 1.0)   # the partner starts over
    assert out[0].name == "MISSION_COUNT" and out[0].fields["count"] == 3
    assert _req(p, 0)[0].fields["seq"] == 0 and _req(p, 1)[0].fields["seq"] == 1


def test_finished_download_whose_final_ack_was_lost_lets_anyone_start_over():
    p = _download_ready(2)
    _req(p, 0), _req(p, 1)                           # every item sent, the partner's ACK never comes
    out = p.handle(wire(_other.mission_request_list_encode(1, 1, MISSION), _other), 2.0)
    assert out[0].name == "MISSION_COUNT" and out[0].fields["target_system"] == 42 and out[0].fields["count"] == 2
    out = _req(p, 0, mav=_other)
    assert out[0].fields["target_system"] == 42 and out[0].fields["target_component"] == 1


def test_float_download_scales_both_coordinates_back_to_degrees():
    p = MissionProtocol()
    upload(p, [item(0, frame=M.MAV_FRAME_GLOBAL_INT), item(1)])
    p.handle(wire(_client.mission_request_list_encode(1, 1, MISSION)), 0.0)
    f0 = _req(p, 0, name="float")[0]
    f1 = _req(p, 1, name="float")[0]
    assert f0.name == f1.name == "MISSION_ITEM"
    assert f0.fields["frame"] == M.MAV_FRAME_GLOBAL and f1.fields["frame"] == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert f0.fields["x"] == pytest.approx(HOME[0] * 1e-7) and f0.fields["y"] == pytest.approx(HOME[1] * 1e-7)
    assert f1.fields["x"] == pytest.approx((HOME[0] + 100) * 1e-7) and f1.fields["y"] == pytest.approx(HOME[1] * 1e-7)
    assert f1.fields["target_system"] == 255 and f1.fields["target_component"] == 190


def test_silent_download_times_out_after_the_protocol_timeout():
    p = _download_ready()
    _req(p, 0, t=1.0)
    assert p.poll(1.0 + PROTOCOL_TIMEOUT_S - 0.01) == [] and p.state == p.SENDLIST
    out = p.poll(1.0 + PROTOCOL_TIMEOUT_S + 0.01)
    assert [r.name for r in out] == ["STATUSTEXT"] and out[0].fields["text"] == "Operation timeout"
    assert p.state == p.IDLE and p.counters["timeouts"] == 1 and len(p.plans[MISSION]) == 3


def test_upload_request_is_repeated_only_after_the_retry_timeout():
    p = MissionProtocol()
    p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    assert p.poll(RETRY_TIMEOUT_S - 0.01) == []
    out = p.poll(RETRY_TIMEOUT_S + 0.01)
    assert out[0].fields == {"target_system": 255, "target_component": 190, "seq": 0, "mission_type": MISSION}


def test_clear_all_of_an_unknown_type_is_an_error_and_busy_transfers_refuse_it():
    p = MissionProtocol()
    upload(p, [item(0)])
    out = p.handle(wire(_client.mission_clear_all_encode(1, 1, 7)), 0.0)
    assert out[0].fields["type"] == M.MAV_MISSION_ERROR and len(p.plans[MISSION]) == 1
    p.handle(wire(_client.mission_count_encode(1, 1, 2, MISSION)), 0.0)
    out = p.handle(wire(_client.mission_clear_all_encode(1, 1, MISSION)), 0.0)
    assert [r.name for r in out] == ["STATUSTEXT"] and len(p.plans[MISSION]) == 1


@pytest.mark.parametrize("declared, result", [
    (2.5, M.MAV_MISSION_ACCEPTED),       # PX4: (uint16_t)(2.5 + 0.5f) = 3, a triangle (Python's round gave 2)
    (2.49, M.MAV_MISSION_ERROR),         # 2: not a polygon
    (3.5, M.MAV_MISSION_ERROR),          # 4 declared, 3 sent: the group is incomplete
])
def test_the_fence_plan_rounds_the_vertex_count_half_up_as_px4(declared, result):
    from sim_bridge.vehicle.mission import check_fence_plan
    cmd = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    items = [MissionItem(i, M.MAV_FRAME_GLOBAL, cmd, 0, 1, declared, 0.0, 0.0, 0.0, HOME[0] + dx, HOME[1] + dy, 0.0,
                         FENCE) for i, (dx, dy) in enumerate(((0, 0), (1000, 0), (0, 1000)))]
    assert check_fence_plan(items) == result
