"""companion/mavlink/transport.py: one link class per scheme behind MavlinkLink (as pymavlink's mavfile family).

Each URL form of the MAVSDK and pymavlink/MAVProxy spellings opens the class of its scheme; each class
carries MAVLink 2 frames both ways over its own socket or port (loopback UDP and TCP on ephemeral
ports, a pseudo-terminal for serial), with udpin replying to the last sender (PX4/MAVSDK udpin
semantics) and tcpin talking to its latest client. A bare MavlinkLink has no socket: what it sends is
counted, never raised.
"""
import asyncio
import os
import tty
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink.transport import (
    LINK_CLASSES, LinkAddress, MavlinkLink, SerialLink, StreamLink, TcpClientLink, TcpServerLink, UdpInLink, UdpLink,
    UdpOutLink, open_link,
)



def _hb(mav):
    return mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def test_every_scheme_has_its_own_class_under_the_one_base():
    assert LINK_CLASSES == {"udpin": UdpInLink, "udpout": UdpOutLink, "tcp": TcpClientLink,
                            "tcpin": TcpServerLink, "serial": SerialLink}
    for cls in LINK_CLASSES.values():
        assert issubclass(cls, MavlinkLink)
    assert issubclass(UdpInLink, UdpLink) and issubclass(UdpOutLink, UdpLink)
    assert issubclass(TcpClientLink, StreamLink) and issubclass(TcpServerLink, StreamLink)


def test_a_bare_link_counts_what_it_cannot_send():
    """No socket: send is refused and counted as tx_no_peer (never raised); the parser still works."""
    link = MavlinkLink(LinkAddress("tcp", "127.0.0.1", 1), source_system=1, source_component=1, queue_size=4)
    assert link.send(_hb(link.mav)) is False
    assert link.stats.tx_no_peer == 1 and link.stats.tx_messages == 0 and link.local_address is None
    enc = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    link.feed(bytes(_hb(enc).pack(enc)))
    assert link.recv_nowait().get_type() == "HEARTBEAT"
    link.close()
    assert link.closed


@pytest.mark.parametrize("listen", ["udpin://127.0.0.1:0", "udp:127.0.0.1:0"])
def test_udpin_replies_to_the_last_sender(listen):
    async def main():
        server = await open_link(listen, source_system=1, source_component=1)
        assert type(server) is UdpInLink
        assert server.send(_hb(server.mav)) is False and server.stats.tx_no_peer == 1   # nobody to answer yet
        port = server.local_address[1]
        client = await open_link(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        assert type(client) is UdpOutLink and client.peer == ("127.0.0.1", port)
        assert client.send(_hb(client.mav))
        msg = await server.recv(2.0)
        assert msg.get_srcSystem() == 255
        assert server.peer[1] == client.local_address[1]                 # the sender's port, learnt
        assert server.send(_hb(server.mav))
        back = await client.recv(2.0)
        assert back.get_srcSystem() == 1
        client.close()
        server.close()
        assert server.local_address is None
    asyncio.run(main())


def test_tcp_client_and_tcpin_server_frame_across_reads():
    """A TCP stream: frames split across writes are framed whole; tcpin answers its latest client."""
    async def main():
        server = await open_link("tcpin://127.0.0.1:0", source_system=1, source_component=1)
        assert type(server) is TcpServerLink
        port = server.local_address[1]
        first = await open_link(f"tcp://127.0.0.1:{port}", source_system=200, source_component=1)
        assert type(first) is TcpClientLink
        frame = bytes(_hb(first.mav).pack(first.mav))
        first.send_raw(frame[:5])
        await asyncio.sleep(0.05)
        first.send_raw(frame[5:])
        assert (await server.recv(2.0)).get_srcSystem() == 200
        second = await open_link(f"tcp:127.0.0.1:{port}", source_system=201, source_component=1)
        assert second.send(_hb(second.mav))
        assert (await server.recv(2.0)).get_srcSystem() == 201
        assert server.send(_hb(server.mav))
        assert (await second.recv(2.0)).get_srcSystem() == 1         # the latest client gets the reply
        for link in (first, second, server):
            link.close()
    asyncio.run(main())


def test_serial_link_carries_frames_both_ways_on_a_pty():
    """A pseudo-terminal stands in for the USB serial device (raw 8N1, as pymavlink opens it)."""
    pytest.importorskip("serial")
    master, slave = os.openpty()
    tty.setraw(master)
    device = os.ttyname(slave)

    async def main():
        link = await open_link(f"{device},115200", source_system=1, source_component=1)
        assert type(link) is SerialLink and link.peer == device and link.address.baud == 115200
        enc = mavlink2.MAVLink(None, srcSystem=9, srcComponent=1)
        os.write(master, bytes(_hb(enc).pack(enc)))
        assert (await link.recv(2.0)).get_srcSystem() == 9
        msg = _hb(link.mav)
        assert link.send(msg)
        await asyncio.sleep(0.05)
        got = os.read(master, 512)
        assert got == bytes(msg.get_msgbuf())
        link.close()
    try:
        asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)


def test_px4_messages_extend_pymavlinks_dialect_with_its_own_runtime():
    """The six PX4 messages are pymavlink messages of the development dialect (one MAVLink_message class,
    one decoder), and each encodes to a frame the dialect's decoder reads back with the same fields."""
    from companion.mavlink import px4_messages
    from companion.mavlink.dialect import mavlink2 as dialect

    assert px4_messages.MAVLink_message is dialect.MAVLink_message
    assert issubclass(px4_messages.MAVLink, dialect.MAVLink)
    enc = px4_messages.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = enc.current_event_sequence_encode(7, 3)
    frame = bytearray(msg.pack(enc))
    back = dialect.MAVLink(None).decode(frame)
    assert back.get_type() == "CURRENT_EVENT_SEQUENCE" and (back.sequence, back.flags) == (7, 3)
    for mid, cls in px4_messages.mavlink_map.items():
        assert dialect.mavlink_map[mid] is cls
