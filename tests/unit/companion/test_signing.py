"""MAVLink 2 message signing per the specification (mavlink.io, "Message Signing").

Timestamps are kept per (link id, system, component) stream, whatever socket a frame
arrives on; replays and old timestamps are refused; a wrong-key frame changes no
state; a correctly signed frame far ahead of the receiver's own clock is refused and
locks nobody out. Frames are made with pymavlink's own signing encoder and sent from
one UDP socket, the case that used to lock a real sender out.
"""
from __future__ import annotations

import asyncio
import socket

from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink.transport import open_link
from companion.mavlink.transport_frames import (SIGNING_UNITS_PER_S, shared_streams,
                                                signing_timestamp_now)

KEY = bytes(range(100, 132))
WRONG = bytes(32)
DAY = 86400 * SIGNING_UNITS_PER_S


def _signed(system: int, key: bytes, timestamp: int, link_id: int = 0, component: int = 1) -> bytes:
    enc = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    enc.signing.secret_key = key
    enc.signing.sign_outgoing = True
    enc.signing.link_id = link_id
    enc.signing.timestamp = timestamp
    hb = enc.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return bytes(hb.pack(enc))


async def _server():
    got = []
    srv = await open_link("udpin://127.0.0.1:0", source_system=1, source_component=1, signing_key=KEY,
                          queue_size=0)
    srv.add_listener(got.append)
    return srv, got


async def _settle(srv, n_expected_bytes, timeout=2.0):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while srv.stats.rx_bytes < n_expected_bytes and loop.time() < end:
        await asyncio.sleep(0.01)


def test_one_socket_future_signed_then_wrong_key_then_true_clock():
    """The measured case: from ONE socket, a correctly signed frame a day ahead (system 250), a
    wrong-key frame a day ahead (249), then right-key frames with a true clock from 249 and 250:
    the first two are refused (future, bad signature) and both true-clock frames are accepted."""
    async def main():
        srv, got = await _server()
        port = srv.local_address[1]
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        now = signing_timestamp_now()
        seq = [_signed(250, KEY, now + DAY), _signed(249, WRONG, now + DAY),
               _signed(249, KEY, now), _signed(250, KEY, now + 1)]
        sent = 0
        for f in seq:
            tx.sendto(f, ("127.0.0.1", port))
            sent += len(f)
        await _settle(srv, sent)
        assert [m.get_srcSystem() for m in got] == [249, 250]
        assert srv.stats.sig_future == 1 and srv.stats.sig_bad == 1
        # our own outgoing timestamp did not jump a day ahead either
        assert srv.mav.signing.timestamp < signing_timestamp_now() + 60 * SIGNING_UNITS_PER_S
        tx.close()
        srv.close()
    asyncio.run(main())


def test_wrong_key_frame_changes_no_state():
    """A wrongly signed frame (any timestamp) leaves the stream table and our timestamp unchanged."""
    async def main():
        srv, got = await _server()
        port = srv.local_address[1]
        streams = shared_streams(KEY)
        before = dict(streams.timestamps)
        ts_before = srv.mav.signing.timestamp
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        f = _signed(77, WRONG, signing_timestamp_now() + 10)
        tx.sendto(f, ("127.0.0.1", port))
        await _settle(srv, len(f))
        assert got == [] and srv.stats.sig_bad == 1
        assert dict(streams.timestamps) == before and srv.mav.signing.timestamp == ts_before
        tx.close()
        srv.close()
    asyncio.run(main())


def test_replays_and_old_timestamps_rejected_across_sockets():
    """A frame accepted on one link is a replay on another link with the same key (one table per
    key); an older timestamp on a known stream and a new stream two minutes old are refused;
    the same timestamps on another link id are another stream."""
    async def main():
        a, got_a = await _server()
        b, got_b = await _server()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        now = signing_timestamp_now()
        first = _signed(60, KEY, now)
        tx.sendto(first, a.local_address)
        await _settle(a, len(first))
        tx.sendto(first, b.local_address)                      # replay on another socket
        older = _signed(60, KEY, now - 5)
        tx.sendto(older, b.local_address)                      # older on a known stream
        stale = _signed(61, KEY, now - 120 * SIGNING_UNITS_PER_S)
        tx.sendto(stale, b.local_address)                      # new stream, 2 minutes old
        other_link = _signed(60, KEY, now, link_id=3)
        tx.sendto(other_link, b.local_address)                 # (link 3, 60, 1) is its own stream
        await _settle(b, len(first) + len(older) + len(stale) + len(other_link))
        assert [m.get_srcSystem() for m in got_a] == [60]
        assert [(m.get_srcSystem(), m.get_link_id()) for m in got_b] == [(60, 3)]
        assert (b.stats.sig_replay, b.stats.sig_stale) == (2, 1)
        tx.close()
        a.close()
        b.close()
    asyncio.run(main())


def test_signed_pair_still_talks_after_a_future_frame():
    """End to end with two slungload links: after a correctly signed far-future frame from the
    client's identity, the client's own frames are still accepted (nobody locked out)."""
    async def main():
        srv, got = await _server()
        cli = await open_link(f"udpout://127.0.0.1:{srv.local_address[1]}", source_system=42,
                              source_component=190, signing_key=KEY)
        cli.send_raw(_signed(42, KEY, signing_timestamp_now() + DAY, component=190))
        cli.send(cli.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        await asyncio.sleep(0.2)
        assert [m.get_srcSystem() for m in got] == [42] and srv.stats.sig_future == 1
        cli.close()
        srv.close()
    asyncio.run(main())
