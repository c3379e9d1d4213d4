"""companion/mavlink/transport.py and px4_modes.py: the MAVLink 2 wire contract.

Checks framing (MAVLink 2 common dialect), signing (MAVLink 2 signing spec:
HMAC-SHA256 over header+payload+CRC+link id+timestamp, replay rejection), the
PX4 custom-mode layout (px4_custom_mode.h), robustness to malformed bytes, and
the pymavlink tlog record format. Everything runs on loopback UDP with
ephemeral ports, so parallel runs do not clash.
"""
import asyncio
import math
import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import px4_modes as M
from companion.mavlink.transport import (
    nonfinite_fields, open_link, parse_signing_key, parse_url,
)

KEY = bytes(range(32))


async def _pair(**server_kw):
    """A udpin server on an ephemeral port and a udpout client aimed at it."""
    server = await open_link("udpin://127.0.0.1:0", source_system=1, source_component=1, **server_kw)
    port = server.local_address[1]
    client_kw = {k: v for k, v in server_kw.items() if k == "signing_key"}
    client = await open_link(f"udpout://127.0.0.1:{port}", source_system=255, source_component=190,
                             **client_kw)
    return server, client


async def _drain(link, timeout=0.3):
    out = []
    while True:
        try:
            out.append(await link.recv(timeout))
        except asyncio.TimeoutError:
            return out


def _heartbeat(mav):
    return mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def test_round_trip_and_reply_to_last_peer():
    """A udpin link answers the last peer (PX4/MAVSDK udpin semantics); frames are MAVLink 2."""
    async def main():
        server, client = await _pair()
        assert client.send(_heartbeat(client.mav))
        msg = await server.recv(2.0)
        assert msg.get_type() == "HEARTBEAT"
        assert msg.get_srcSystem() == 255 and msg.get_srcComponent() == 190
        assert msg.get_msgbuf()[0] == 0xFD  # MAVLink 2 magic
        assert server.peer is not None
        # server now replies to the client
        assert server.send(server.mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR,
                                                       mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0))
        reply = await client.recv(2.0)
        assert reply.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and reply.get_srcSystem() == 1
        assert server.stats.rx_messages == 1 and client.stats.tx_messages == 1
        server.close(); client.close()
    asyncio.run(main())


def test_malformed_bytes_are_counted_never_raised():
    """Garbage, a truncated frame and a wrong-CRC frame are skipped; the next good frame still arrives."""
    async def main():
        server, client = await _pair()
        good = _heartbeat(client.mav).pack(client.mav)
        bad_crc = bytearray(good); bad_crc[-1] ^= 0xFF
        client.send_raw(b"\x00\x01garbage\xff" * 10)
        client.send_raw(good[:7])                  # truncated
        client.send_raw(bytes(bad_crc))            # wrong CRC
        client.send_raw(b"\xfd\xff\x00\x00")       # header claiming 255 bytes, then nothing
        client.send_raw(bytes(range(256)))
        client.send(_heartbeat(client.mav))
        msgs = await _drain(server)
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
        assert server.stats.bad_crc >= 1
        assert server.stats.parse_errors >= 3
        server.close(); client.close()
    asyncio.run(main())


def test_nonfinite_messages_are_refused_on_send():
    """A NaN or inf float field never goes on the wire unless explicitly allowed."""
    async def main():
        server, client = await _pair()
        sp = client.mav.set_position_target_local_ned_encode(
            0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0, float("nan"), 0.0, -10.0,
            0, 0, 0, 0, 0, 0, 0, 0)
        assert nonfinite_fields(sp) == ["x"]
        assert client.send(sp) is False
        assert client.stats.refused_nonfinite == 1
        assert client.send(sp, allow_nonfinite=True)
        msgs = await _drain(server)
        assert len(msgs) == 1 and math.isnan(msgs[0].x)
        server.close(); client.close()
    asyncio.run(main())


def test_signing_drops_unsigned_and_wrong_key_accepts_signed():
    """MAVLink 2 signing: only frames signed with our key are delivered; others are counted."""
    async def main():
        server, client = await _pair(signing_key=KEY)
        unsigned = await open_link(f"udpout://127.0.0.1:{server.local_address[1]}",
                                   source_system=250, source_component=1)
        wrong = await open_link(f"udpout://127.0.0.1:{server.local_address[1]}",
                                source_system=251, source_component=1, signing_key=bytes(32))
        unsigned.send(_heartbeat(unsigned.mav))
        wrong.send(_heartbeat(wrong.mav))
        client.send(_heartbeat(client.mav))
        msgs = await _drain(server)
        assert [m.get_srcSystem() for m in msgs] == [255]
        assert msgs[0].get_signed()
        assert server.stats.dropped_unsigned == 2
        # replay of an accepted signed frame is rejected (timestamp not increasing)
        frame = bytes(msgs[0].get_msgbuf())
        client.send_raw(frame)
        assert await _drain(server) == []
        assert server.stats.dropped_unsigned == 3
        for link in (server, client, unsigned, wrong):
            link.close()
    asyncio.run(main())


def test_forged_future_timestamp_does_not_lock_out_the_real_sender():
    """A wrongly signed frame with a far-future timestamp must not advance the stream timestamp."""
    async def main():
        server, client = await _pair(signing_key=KEY)
        client.send(_heartbeat(client.mav))
        assert len(await _drain(server)) == 1
        forged = bytearray(_heartbeat(client.mav).pack(client.mav))
        forged[-12:-6] = struct.pack("<Q", 2**47)[:6]    # future timestamp, signature now wrong
        client.send_raw(bytes(forged))
        client.send(_heartbeat(client.mav))
        msgs = await _drain(server)
        assert len(msgs) == 1 and msgs[0].get_signed()
        server.close(); client.close()
    asyncio.run(main())


def test_tlog_is_readable_by_pymavlink(tmp_path):
    """The tlog holds 8-byte big-endian microsecond stamps + raw frames, as mavutil reads them."""
    path = tmp_path / "x.tlog"

    async def main():
        server, client = await _pair(tlog_path=path)
        client.send(_heartbeat(client.mav))
        await server.recv(2.0)
        server.send(server.mav.system_time_encode(123, 456))
        await client.recv(2.0)
        server.close(); client.close()
    asyncio.run(main())
    log = mavutil.mavlink_connection(str(path))
    types = []
    while (m := log.recv_match()) is not None:
        types.append(m.get_type())
        assert m._timestamp > 1.6e9
    assert types == ["HEARTBEAT", "SYSTEM_TIME"]


def test_url_parsing_and_errors():
    """URL forms of the module docstring; bad ones raise ValueError naming the URL and every accepted form."""
    a = parse_url("udpout://127.0.0.1:14540?local_port=14580")
    assert (a.scheme, a.host, a.port, a.local_port) == ("udpout", "127.0.0.1", 14540, 14580)
    assert parse_url("udpin://0.0.0.0:14540").scheme == "udpin"
    assert parse_url("udp://:14540").host == "0.0.0.0"
    s = parse_url("serial:///dev/ttyACM0:921600")
    assert (s.device, s.baud) == ("/dev/ttyACM0", 921600)
    for bad in ("14540", "foo://x:1", "udpin://host", "udpout://h:1?bogus=1", "udpin://h:1?local_port=2",
                "bogus:1.2.3.4:5", ""):
        with pytest.raises(ValueError, match="url") as ei:
            parse_url(bad)
        for form in ("udpin://", "udp://", "udpout://", "tcp://", "tcpin://", "serial://", "udpin:HOST:PORT",
                     "udp:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "/dev/ttyACM0"):
            assert form in str(ei.value), (bad, form)
    assert parse_signing_key(KEY.hex()) == KEY
    with pytest.raises(ValueError):
        parse_signing_key("abcd")


@pytest.mark.parametrize("mavsdk,pymav", [
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540"),
    ("udp://:14540", "udpin:0.0.0.0:14540"),
    ("udp://127.0.0.1:14550", "udp:127.0.0.1:14550"),
    ("udpout://127.0.0.1:14550", "udpout:127.0.0.1:14550"),
    ("tcp://10.0.0.2:5760", "tcp:10.0.0.2:5760"),
    ("tcpout://10.0.0.2:5760", "tcp:10.0.0.2:5760"),
    ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760"),
    ("serial:///dev/ttyACM0:57600", "/dev/ttyACM0"),
    ("serial:///dev/ttyUSB0:921600", "/dev/ttyUSB0,921600"),
    ("serial:///dev/ttyUSB0:921600", "serial:/dev/ttyUSB0:921600"),
])
def test_mavsdk_and_pymavlink_forms_parse_to_the_same_link(mavsdk, pymav):
    """MAVSDK-style and pymavlink/MAVProxy-style connection strings name the same link."""
    assert parse_url(mavsdk) == parse_url(pymav)
    assert parse_url("/dev/ttyACM0", baud=115200).baud == 115200      # --baud for a bare device


def test_taken_port_names_url_port_and_hint():
    """A port already in use (PX4 SITL, a ground station) gives one line with the URL, the port and a hint."""
    import socket

    from companion.mavlink.transport import LinkOpenError

    async def main():
        first = await open_link("udpin://127.0.0.1:0", source_system=1, source_component=1)
        port = first.local_address[1]
        try:
            with pytest.raises(LinkOpenError) as ei:
                await open_link(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
            msg = str(ei.value)
            assert f"udpin://127.0.0.1:{port}" in msg and f"(port {port})" in msg
            assert "is PX4 SITL or a ground station already using it? use --listen/--connect" in msg
            assert "\n" not in msg and isinstance(ei.value, OSError)
        finally:
            first.close()
        tcp = socket.socket()
        tcp.bind(("127.0.0.1", 0))
        tcp.listen()
        tport = tcp.getsockname()[1]
        try:
            with pytest.raises(LinkOpenError, match=f"port {tport}"):
                await open_link(f"tcpin://127.0.0.1:{tport}", source_system=1, source_component=1)
        finally:
            tcp.close()
    asyncio.run(main())


def test_px4_custom_mode_layout():
    """px4_custom_mode.h: main mode in bits 16-23, sub mode in 24-31; OFFBOARD is 6, HOLD is AUTO.LOITER."""
    assert M.encode_custom_mode(*M.mode_from_name("OFFBOARD")) == 6 << 16
    hold = M.encode_custom_mode(*M.mode_from_name("HOLD"))
    assert hold == (4 << 16) | (3 << 24)
    assert M.decode_custom_mode(hold) == (4, 3)
    assert M.mode_name(4, 6) == "LAND"
    assert M.mode_name(3, 1) == "POSCTL"
    assert M.heartbeat_mode_name(M.BASE_MODE_CUSTOM | M.BASE_MODE_ARMED, hold) == "HOLD"
    assert M.is_armed(M.BASE_MODE_CUSTOM | M.BASE_MODE_ARMED)
    assert not M.is_armed(M.BASE_MODE_CUSTOM)
    with pytest.raises(ValueError, match="unknown PX4 mode"):
        M.mode_from_name("WARP")


def test_tcp_client_server_round_trip():
    """tcp:// and tcpin:// carry MAVLink 2 frames both ways (stream parsing across chunks)."""
    async def main():
        server = await open_link("tcpin://127.0.0.1:0", source_system=1, source_component=1)
        port = server.local_address[1]
        client = await open_link(f"tcp://127.0.0.1:{port}", source_system=255, source_component=190)
        for _ in range(100):
            if server.peer is not None:
                break
            await asyncio.sleep(0.01)
        for _ in range(5):
            client.send(_heartbeat(client.mav))
        msgs = [await server.recv(2.0) for _ in range(5)]
        assert [m.get_seq() for m in msgs] == [0, 1, 2, 3, 4]
        server.send(server.mav.system_time_encode(1, 2))
        assert (await client.recv(2.0)).get_type() == "SYSTEM_TIME"
        client.close(); server.close()
    asyncio.run(main())


def test_serial_link_on_a_pseudo_terminal():
    """serial://DEVICE:BAUD (pyserial raw 8N1, loop.add_reader): frames split across reads still parse."""
    import os

    async def main():
        master, slave = os.openpty()
        try:
            link = await open_link(f"serial://{os.ttyname(slave)}:57600", source_system=1, source_component=1)
            enc = mavlink2.MAVLink(None, srcSystem=9, srcComponent=9)
            frame = _heartbeat(enc).pack(enc)
            os.write(master, frame[:5])
            await asyncio.sleep(0.05)
            os.write(master, frame[5:] + b"\x00garbage" + frame)
            msgs = [await link.recv(2.0), await link.recv(2.0)]
            assert [m.get_srcSystem() for m in msgs] == [9, 9]
            assert link.send(link.mav.system_time_encode(5, 6))
            await asyncio.sleep(0.05)
            out = os.read(master, 4096)
            dec = mavlink2.MAVLink(None)
            assert dec.parse_buffer(out)[0].get_type() == "SYSTEM_TIME"
            link.close()
        finally:
            os.close(master)
            os.close(slave)
    asyncio.run(main())


# --------------------------------------------------------------------------- resynchronisation
def _bare_link(**kw):
    """A MavlinkLink that is never opened: its parser is fed directly (no sockets)."""
    from companion.mavlink.transport import LinkAddress, MavlinkLink
    return MavlinkLink(LinkAddress("tcp", "127.0.0.1", 1), source_system=1, source_component=1, **kw)


def _frames(n, seed=0):
    import random
    rng = random.Random(seed)
    enc = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    out = []
    for k in range(n):
        m = (enc.ping_encode(rng.getrandbits(48), k, 0, 0) if k % 3 == 0 else
             enc.command_long_encode(1, 1, 400, 0, *[rng.uniform(-5, 5) for _ in range(7)]) if k % 3 == 1 else
             enc.local_position_ned_encode(k, *[rng.uniform(-50, 50) for _ in range(6)]))
        out.append(bytes(m.pack(enc)))
        enc.seq = (enc.seq + 1) % 256
    return out


def test_stream_resync_never_loses_the_frame_after_a_truncated_one():
    """2000 seeded cases: [A truncated at a random byte][B] fed as a stream (in random chunks) and
    as one datagram: B is always delivered (the parser restarts at the byte after A's start)."""
    import random
    rng = random.Random(14)
    frames = _frames(60)
    for case in range(2000):
        a, b = rng.sample(frames, 2)
        cut = rng.randrange(1, len(a))
        data = a[:cut] + b
        for datagram in (False, True):
            link = _bare_link(queue_size=16)
            got = []
            link.add_listener(got.append)
            if datagram:
                link.feed(data, None, datagram=True)
            else:
                k = 0
                while k < len(data):
                    step = rng.randrange(1, 40)
                    link.feed(data[k:k + step])
                    k += step
            assert [bytes(m.get_msgbuf()) for m in got] == [b], (case, cut, datagram)


def test_tcp_resync_answers_the_valid_frame():
    """The vehicle on tcpin: a truncated COMMAND_LONG, then a valid PING on the same TCP stream,
    and nothing after it: the vehicle answers the PING (the truncated frame does not swallow it)."""
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

    async def main():
        probe = await open_link("tcpin://127.0.0.1:0", source_system=1, source_component=1)
        port = probe.local_address[1]
        probe.close()
        v = SimVehicle(config=VehicleConfig(links=(f"tcpin://127.0.0.1:{port}",), lockstep=True))
        await v.start()
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        enc = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        cmd = bytes(enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc))
        ping = bytes(enc.ping_encode(123456, 77, 0, 0).pack(enc))
        writer.write(cmd[:9] + ping)
        await writer.drain()
        dec = mavlink2.MAVLink(None)
        answered = None
        for _ in range(100):
            await v.advance(0.02)
            try:
                data = await asyncio.wait_for(reader.read(65536), 0.05)
            except asyncio.TimeoutError:
                continue
            for m in dec.parse_buffer(data) or []:
                if m.get_type() == "PING" and m.seq == 77 and m.target_system == 255:
                    answered = m
            if answered:
                break
        assert answered is not None and answered.time_usec == 123456
        assert v.links[0].stats.parse_errors >= 1
        writer.close()
        await v.stop()
    asyncio.run(main())


def test_serial_resync_after_truncated_frame():
    """serial (pyserial on a pseudo-terminal): a truncated frame then a valid one: the valid one arrives."""
    import os

    async def main():
        master, slave = os.openpty()
        try:
            link = await open_link(os.ttyname(slave), source_system=1, source_component=1)
            a, b = _frames(2, seed=3)
            os.write(master, a[:len(a) // 2] + b)
            m = await link.recv(2.0)
            assert bytes(m.get_msgbuf()) == b
            link.close()
        finally:
            os.close(master)
            os.close(slave)
    asyncio.run(main())


# --------------------------------------------------------------------------- accounting
def test_lost_reordered_duplicated_counted_separately():
    """Sequence numbers: a 2-frame gap is 2 lost; a late frame is reordered (not lost); a repeat is
    a duplicate; counts per stream and in the link's stats (issue: reorders were counted as lost)."""
    link = _bare_link(queue_size=0)
    frames = _frames(20)
    order = [0, 1, 2, 5, 3, 4, 6, 6, 7, 10, 11, 11, 12]     # 8, 9 lost; 3, 4 late; 6, 11 twice
    for k in order:
        link.feed(frames[k])
    c = link.stream_counts()["7/1"]
    assert c == {"received": 11, "lost": 2, "reordered": 2, "duplicated": 2}
    st = link.stats
    assert (st.rx_lost, st.rx_reordered, st.rx_duplicated) == (2, 2, 2)
    # wrap-around is in order
    link2 = _bare_link(queue_size=0)
    many = _frames(300)
    for f in many:
        link2.feed(f)
    assert link2.stream_counts()["7/1"] == {"received": 300, "lost": 0, "reordered": 0, "duplicated": 0}


def test_listener_exceptions_are_counted_by_kind():
    """An exception in a listener never stops the link; it is counted by where and kind."""
    link = _bare_link(queue_size=0)
    seen = []

    def bad(m):
        seen.append(m)
        raise KeyError("body_rate_des_rad_s")
    link.add_listener(bad)
    for f in _frames(3):
        link.feed(f)
    assert len(seen) == 3
    assert link.stats.errors == {"listener:KeyError": 3}


def test_serve_on_a_taken_port_names_the_port(tmp_path):
    """`slungload serve --listen udpin://127.0.0.1:PORT` with PORT taken: one line naming URL and port."""
    import socket
    import subprocess
    import sys

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        p = subprocess.run([sys.executable, "-m", "companion.cli", "serve", "--listen", f"udpin:127.0.0.1:{port}",
                            "--status-interval", "0"], capture_output=True, text=True, timeout=60)
    finally:
        s.close()
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode != 0 and len(err) == 1, p.stderr
    assert f"port {port}" in err[0] and "already using it? use --listen/--connect" in err[0]


def test_vehicle_link_counts_reordered_not_lost():
    """The companion's VehicleLink: a vehicle stream delivered with every pair swapped (nothing
    dropped) has loss 0 and is counted as reordered (it used to read as 87.5 % loss)."""
    from companion.mavlink.link import VehicleLink

    link = _bare_link(queue_size=0)
    vl = VehicleLink(link)
    enc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = []
    for k in range(64):
        msgs.append(enc.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0)
                    if k == 0 else enc.local_position_ned_encode(k, 0, 0, -10, 0, 0, 0))
        msgs[-1].pack(enc)
        enc.seq = (enc.seq + 1) % 256
    order = [0] + [j for k in range(1, 63, 2) for j in (k + 1, k)] + [63]
    for k in order:
        vl.handle(msgs[k])
    assert vl.rx_lost == 0 and vl.loss_fraction == 0.0
    assert vl.rx_reordered == 31 and vl.rx_duplicated == 0


def test_late_heartbeat_does_not_undo_a_mode_change():
    """A reordering link (the lossy-link safety test's proxy, 50 ms jitter) can deliver the HOLD heartbeat
    sent just before the switch after the OFFBOARD one PX4 sends on it; taken at face value it read as
    'vehicle left OFFBOARD' (exit 4) with nothing flown. A heartbeat behind its stream keeps the newer
    mode; a component's own sequence (the camera's) does not make the autopilot's look late."""
    from companion.mavlink.link import VehicleLink
    from companion.mavlink.px4_modes import heartbeat_mode_name

    vl = VehicleLink(_bare_link(queue_size=0))
    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    cam = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)
    flags = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED

    def hb(enc, custom):
        m = enc.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, flags, custom, 4)
        m.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        return m

    hold, offboard = 50593792, 393216          # PX4 custom modes AUTO.LOITER and OFFBOARD (main mode 6)
    old, new = hb(ap, hold), hb(ap, offboard)
    for _ in range(30):                        # the camera's stream is ahead of the autopilot's
        m = cam.landing_target_encode(0, 0, 12, 0.0, 0.0, 1.0, 0.1, 0.1)
        m.pack(cam)
        cam.seq = (cam.seq + 1) % 256
        vl.handle(m)
    vl.handle(new)
    vl.handle(old)                             # delivered late
    assert vl.telemetry.mode == heartbeat_mode_name(flags, offboard) and vl.telemetry.armed
    assert vl.stale_heartbeats == 1 and vl.rx_reordered == 1 and vl.rx_lost == 0
    vl.handle(hb(ap, hold))                    # a newer HOLD heartbeat is a mode change
    assert vl.telemetry.mode == heartbeat_mode_name(flags, hold)
    # 50 ms of jitter on a 700 frames/s stream: the newest heartbeat arrives after frames sent after it
    # (so it is "reordered" in the stream); it is still newer than the last heartbeat, and is taken
    newest = hb(ap, offboard)
    later = []
    for k in range(20):
        m = ap.local_position_ned_encode(k, 0, 0, -10, 0, 0, 0)
        m.pack(ap)
        ap.seq = (ap.seq + 1) % 256
        later.append(m)
    for m in later:
        vl.handle(m)
    vl.handle(newest)
    assert vl.telemetry.mode == heartbeat_mode_name(flags, offboard) and vl.stale_heartbeats == 1
    # a heartbeat after more than half a sequence cycle of frames is not judged by seq: taken
    for k in range(200):
        m = ap.local_position_ned_encode(k, 0, 0, -10, 0, 0, 0)
        m.pack(ap)
        ap.seq = (ap.seq + 1) % 256
        vl.handle(m)
    ap.seq = (ap.seq - 150) % 256              # its seq reads as 'behind' modulo 256
    vl.handle(hb(ap, hold))
    assert vl.telemetry.mode == heartbeat_mode_name(flags, hold) and vl.stale_heartbeats == 1
    # after an outage (the last heartbeat taken longer ago than the window) seq says nothing about age
    import companion.mavlink.link as link_mod
    key = (1, 1)
    s_last, f_last, t_last = vl._last_heartbeat[key]
    vl._last_heartbeat[key] = (s_last, f_last, t_last - link_mod.STALE_HEARTBEAT_WINDOW_S - 0.1)
    ap.seq = (s_last - 5) % 256                # 'behind', and no frames since
    vl.handle(hb(ap, offboard))
    assert vl.telemetry.mode == heartbeat_mode_name(flags, offboard) and vl.stale_heartbeats == 1


def test_priority_flood_is_bounded_too():
    """A flood of heartbeats (a priority message) cannot take unbounded CPU: from empty token
    buckets, one read of the socket decodes at most what the buckets refill over the elapsed
    loop time; the rest queues (bounded) or is shed."""
    import socket

    from companion.mavlink.transport import BULK_BACKLOG_MAX, BULK_RATE_PER_S, PRIORITY_RATE_PER_S

    async def main():
        link = await open_link("udpin://127.0.0.1:0", source_system=1, source_component=1, queue_size=0)
        loop = asyncio.get_running_loop()
        loop.remove_reader(link._udp_sock.fileno())          # read by hand below
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        enc = mavlink2.MAVLink(None, srcSystem=9, srcComponent=1)
        hb = bytes(_heartbeat(enc).pack(enc))
        for _ in range(3000):
            tx.sendto(hb, link.local_address)
        await asyncio.sleep(0.05)
        t0 = loop.time()
        link._tokens, link._ptokens, link._tokens_t = 0.0, 10.0, t0     # empty buckets but 10 priority
        n = link.read_udp(10_000)
        elapsed = loop.time() - t0
        assert n == 3000
        bound = 10 + (PRIORITY_RATE_PER_S + BULK_RATE_PER_S) * elapsed + 2
        assert link.stats.rx_messages <= bound, (link.stats.rx_messages, elapsed)
        assert link._backlog_len + link.stats.shed + link.stats.rx_messages == 3000
        assert link._backlog_len <= BULK_BACKLOG_MAX
        tx.close()
        link.close()
    asyncio.run(main())


def _unknown_frame(seq: int, msg_id: int = 60001, payload: bytes = bytes(range(46)), sysid: int = 7) -> bytes:
    """A MAVLink 2 frame of an id the dialect does not define (its CRC cannot be checked: any two bytes)."""
    hdr = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, sysid, 1, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
    return hdr + payload + b"\x12\x34"


def test_unknown_message_frames_are_skipped_whole_and_their_sequence_counted():
    """A frame of an id the dialect does not define (PX4 sent six such before companion/mavlink/px4_messages.xml)
    is skipped whole (never resynchronised into, where a 0xFD/0xFE byte of its payload would read as a
    frame), counted by id, and its seq is accounted: known frames around it show no loss."""
    enc = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    ping = lambda: bytes(enc.ping_encode(1, 2, 0, 0).pack(enc))       # noqa: E731
    a = ping()                                                          # seq 0
    u = _unknown_frame(1, payload=bytes([0xFD, 0xFE] * 23))             # seq 1, magic bytes inside
    enc.seq = 2
    b = ping()                                                          # seq 2
    for datagram in (True, False):
        link = _bare_link(queue_size=16)
        got, unknown = [], []
        link.add_listener(got.append)
        link.add_listener(lambda m: unknown.append(m) if m.get_type().startswith("UNKNOWN") else None, unknown=True)
        if datagram:
            link.feed(a + u + b, None, datagram=True)
            link.feed(u, None, datagram=True)         # a datagram of one unknown frame (seq 1 again)
        else:
            for k in range(0, len(a + u + b), 7):
                link.feed((a + u + b)[k:k + 7])
        assert [m.get_type() for m in got if not m.get_type().startswith("UNKNOWN")] == ["PING", "PING"]
        assert unknown and unknown[0].get_msgId() == 60001 and unknown[0].get_seq() == 1
        assert link.stats.unknown_ids[60001] >= 1
        assert link.stats.parse_errors == 0 and link.stats.bad_crc == 0
        assert link.stats.rx_lost == 0, link.stats


def test_unknown_id_header_of_a_truncated_frame_does_not_swallow_the_next():
    """A truncated frame whose cut header reads as an unknown id spanning the next (valid) frame:
    the valid frame inside is delivered (the unknown 'frame' is resynchronised by one byte)."""
    frames = _frames(3)
    b = frames[1]
    head = bytes([0xFD, len(b) + 4, 0, 0])       # 4 bytes of a cut header; the rest reads from b
    for datagram in (True, False):
        link = _bare_link(queue_size=16)
        got = []
        link.add_listener(got.append)
        if datagram:
            link.feed(head + b, None, datagram=True)
        else:
            link.feed(head + b)
            link.feed(frames[2])
        assert bytes(got[0].get_msgbuf()) == b


#: one frame of each message PX4 v1.17 SITL sent that pymavlink 2.4.50 does not define (from a fly tlog)
PX4_FRAMES = {
    "LINK_NODE_STATUS": "fd150000981701080000a066300000000000cf4c00000000000098020000014cf6",
    "ESC_INFO": "fd2e0000f31701220100204c2a00000000000000000000000000000000000000000000000000000000000000"
                "d007d007d007d0070004000f19e8",
    "ESC_STATUS": "fd280000f41701230100204c2a0000000000000000000000000000000000000000009a9981419a9981419a99"
                  "81419a9981418d9b",
    "TIME_ESTIMATE_TO_TARGET": "fd140000dd17017c010000000000ffffffffffffffffffffffffffffffffcbb4",
    "EVENT": "fd1e0000d017019a0100e093a801d40f00000000000088000000120180000000803a0180803a0180c0ff",
    "CURRENT_EVENT_SEQUENCE": "fd0100005317019b0100070f83",
}


@pytest.mark.parametrize("name", sorted(PX4_FRAMES))
def test_every_message_px4_sends_decodes_with_its_crc(name):
    """PX4's own frames of the six messages companion/mavlink/px4_messages.xml adds decode: their CRC (with
    the CRC_EXTRA mavgen computes from the fields) is valid, so the field definitions are PX4's."""
    link = _bare_link(queue_size=16)
    got = []
    link.add_listener(got.append)
    link.feed(bytes.fromhex(PX4_FRAMES[name]), None, datagram=True)
    assert [m.get_type() for m in got] == [name]
    assert link.stats.bad_crc == 0 and link.stats.unknown_messages == 0 and link.stats.parse_errors == 0
    if name == "ESC_STATUS":
        assert got[0].voltage == pytest.approx([16.2] * 4, abs=1e-5)      # the Pelican's 4S battery
