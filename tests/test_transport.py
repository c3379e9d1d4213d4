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
    """URL forms of the module docstring; bad ones raise ValueError naming the URL."""
    a = parse_url("udpout://127.0.0.1:14540?local_port=14580")
    assert (a.scheme, a.host, a.port, a.local_port) == ("udpout", "127.0.0.1", 14540, 14580)
    assert parse_url("udpin://0.0.0.0:14540").scheme == "udpin"
    assert parse_url("udp://:14540").host == "0.0.0.0"
    s = parse_url("serial:///dev/ttyACM0:921600")
    assert (s.device, s.baud) == ("/dev/ttyACM0", 921600)
    for bad in ("14540", "foo://x:1", "udpin://host", "udpout://h:1?bogus=1", "udpin://h:1?local_port=2"):
        with pytest.raises(ValueError, match="url"):
            parse_url(bad)
    assert parse_signing_key(KEY.hex()) == KEY
    with pytest.raises(ValueError):
        parse_signing_key("abcd")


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
    """serial://DEVICE:BAUD (termios raw mode, loop.add_reader): frames split across reads still parse."""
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
