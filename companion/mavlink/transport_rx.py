"""The receive path of the MAVLink transport (:mod:`companion.mavlink.transport`): framing with
resynchronisation and classification (signing, sequence accounting, listeners, queue) in
:class:`ReceivePath`, the base of every link; UDP flood control in :class:`DatagramIntake`, which
only the UDP links add. The behaviour is described in the ``transport`` module docstring
("Framing and resynchronisation", "Flood control", "Link accounting").

``ReceivePath`` uses the attributes ``MavlinkLink.__init__`` creates: ``mav``, ``stats``, ``errors``,
``_signing``, ``_allow_unsigned``, ``_listeners``, ``_unknown_listeners``, ``_tlog``, ``_use_queue``,
``_queue``, ``_closed``, ``_rxbuf``, ``_streams``, ``_probe``; a link that learns its peer from what
it receives (udpin) overrides :meth:`ReceivePath.accepted_from`. ``DatagramIntake`` keeps its own
state (:meth:`DatagramIntake.reset_flood_control`) and reads the link's ``_loop`` and ``_udp_sock``.
"""
from __future__ import annotations

import asyncio
import collections
from typing import Any

from companion.mavlink.dialect import mavlink2

from companion.mavlink.transport_frames import MAGIC_V1, MAGIC_V2, SequenceTracker, frame_extent, msg_id_of

MAVLinkMessage = mavlink2.MAVLink_message

#: Receive buffer requested for UDP sockets [bytes] and datagrams read per wake-up.
UDP_RCVBUF_BYTES = 1 << 22
UDP_MAX_READS_PER_WAKEUP = 4096
#: Non-priority datagrams decoded per event-loop iteration, and the backlog kept beyond that.
BULK_BUDGET_PER_TICK = 256
BULK_SLICE = 16                  # backlog datagrams decoded between two reads of the socket
BULK_RATE_PER_S = 20_000.0       # backlog decodes per second at most (a link carries 1-5 k msg/s)
BULK_BURST = 4096.0
#: Priority decodes per second at most, and burst (legitimate commands, PINGs and heartbeats
#: come at a few per second; beyond this a flood of them is queued like other frames).
PRIORITY_RATE_PER_S = 2000.0
PRIORITY_BURST = 500.0
BULK_BACKLOG_MAX = 2048          # per sender
BULK_MAX_SENDERS = 16
#: Message ids decoded ahead of the backlog: HEARTBEAT, PING, SET_MODE, COMMAND_INT/LONG/ACK.
PRIORITY_MSG_IDS = frozenset({0, 4, 11, 75, 76, 77})


class ReceivePath:
    """Framing and classification of one link (see the module docstring)."""

    def accepted_from(self, addr: Any) -> None:
        """A decodable message from ``addr`` (a datagram's sender) was accepted; a link that replies to
        the last sender (udpin) takes it as its peer. Nothing to do for the others."""

    def reset_parser(self) -> None:
        """Drop a partial frame (a new stream connection starts at a frame boundary)."""
        if self._rxbuf:
            self.stats.parse_errors += 1  # a truncated frame left over
        self._rxbuf = bytearray()

    def _decode(self, frame: bytearray) -> MAVLinkMessage | None:
        """Decode one complete frame; None (counted) when it is bad."""
        mav = self.mav
        mav.last_sig_reject = None
        try:
            m = mav.decode(frame)
        except mavlink2.MAVError as exc:
            text = str(getattr(exc, "message", exc))
            if "CRC" in text:
                self.stats.bad_crc += 1
            elif "signature" in text.lower():
                self._count_sig_reject()
            else:
                self.stats.parse_errors += 1
            return None
        except Exception as exc:    # pymavlink bug on hostile input: counted, never raised
            self.stats.parse_errors += 1
            self.errors.record("decode", exc)
            return None
        if isinstance(m, mavlink2.MAVLink_unknown):     # pymavlink leaves its header empty: from the frame
            if frame[0] == MAGIC_V2:
                m._header = mavlink2.MAVLink_header(msg_id_of(frame), frame[2], frame[3], frame[1], frame[4],
                                                    frame[5], frame[6])
            else:
                m._header = mavlink2.MAVLink_header(frame[5], 0, 0, frame[1], frame[2], frame[3], frame[4])
        return m

    def _decodes(self, buf, j: int, size: int) -> bool:
        """The complete frame ``buf[j:j + size]`` has a known id and decodes (a probe without signing state)."""
        if msg_id_of(buf[j:j + 10]) not in mavlink2.mavlink_map:
            return False
        try:
            self._probe.decode(bytearray(buf[j:j + size]))
            return True
        except mavlink2.MAVError:
            return False
        except Exception as exc:      # pymavlink bug on hostile input: counted
            self.errors.record("probe", exc)
            return False

    def _unknown_fits(self, buf, pos: int, size: int, datagram: bool) -> bool | None:
        """Is the frame of an unknown message id at ``buf[pos]`` (its CRC cannot be checked) a frame?

        False when a complete, decodable frame starts inside it (it is the cut header of a truncated
        frame) or something other than a frame follows it; True when it ends where a datagram ends or
        where a complete frame starts (on a stream: wait, None, until that next frame is complete)."""
        end, n = pos + size, len(buf)
        j = pos + 1
        while j < min(end, n):
            j2, j1 = buf.find(MAGIC_V2, j, end), buf.find(MAGIC_V1, j, end)
            cands = [x for x in (j1, j2) if x >= 0]
            if not cands:
                break
            j = min(cands)
            inner = frame_extent(buf, j)
            if inner is not None and inner > 0 and j + inner <= n and self._decodes(buf, j, inner):
                return False
            j += 1
        if end >= n:
            return True if datagram else None
        if buf[end] not in (MAGIC_V2, MAGIC_V1):
            return False
        if datagram:
            return True
        nxt = frame_extent(buf, end)
        if nxt is not None and nxt <= 0:
            return False
        if nxt is None or end + nxt > n:
            return None                               # wait for the frame after it
        return msg_id_of(buf[end:end + 10]) not in mavlink2.mavlink_map or self._decodes(buf, end, nxt)

    def _count_sig_reject(self) -> None:
        self.stats.dropped_unsigned += 1
        why = self.mav.last_sig_reject
        if why == "replay":
            self.stats.sig_replay += 1
        elif why == "stale":
            self.stats.sig_stale += 1
        elif why == "future":
            self.stats.sig_future += 1
        else:
            self.stats.sig_bad += 1

    def _complete_frame_after(self, buf: bytearray, start: int) -> int:
        """Index of the first complete, decodable frame starting after ``start`` (or -1)."""
        n = len(buf)
        j = start + 1
        while j < n:
            j2 = buf.find(MAGIC_V2, j)
            j1 = buf.find(MAGIC_V1, j)
            cands = [x for x in (j1, j2) if x >= 0]
            if not cands:
                return -1
            j = min(cands)
            size = frame_extent(buf, j)
            if size is not None and size > 0 and j + size <= n and msg_id_of(buf[j:j + 10]) in mavlink2.mavlink_map:
                try:   # a probe without signing state: it touches no stream timestamps
                    self._probe.decode(bytearray(buf[j:j + size]))
                    return j
                except mavlink2.MAVError:
                    pass                        # not a frame: the expected outcome of most probes
                except Exception as exc:        # pymavlink bug on hostile input: counted
                    self.errors.record("probe", exc)
            j += 1
        return -1

    def feed(self, data: bytes, addr: Any = None, datagram: bool = False) -> None:
        """Frame and decode received bytes (see "Framing and resynchronisation"); never raises.

        The one entry of received bytes: the socket readers call it, and so can a test or a fuzzer."""
        self.stats.rx_bytes += len(data)
        if datagram:
            buf = bytearray(data)
        else:
            buf = self._rxbuf
            buf += data
        pos, n = 0, len(buf)
        while pos < n:
            b = buf[pos]
            if b != MAGIC_V2 and b != MAGIC_V1:
                j2, j1 = buf.find(MAGIC_V2, pos), buf.find(MAGIC_V1, pos)
                nxt = min([x for x in (j1, j2) if x >= 0], default=n)
                self.stats.parse_errors += 1     # one run of bytes before a magic byte
                pos = nxt
                continue
            size = frame_extent(buf, pos)
            if size == -1:
                self.stats.parse_errors += 1
                pos += 1
                continue
            if size is None or pos + size > n:
                later = self._complete_frame_after(buf, pos)
                if later >= 0:                    # this frame was truncated: the next one is whole
                    self.stats.parse_errors += 1
                    pos = later
                    continue
                break                             # wait for more bytes (streams)
            frame = buf[pos:pos + size]
            m = self._decode(frame)
            if m is not None and isinstance(m, mavlink2.MAVLink_unknown):
                fits = self._unknown_fits(buf, pos, size, datagram)
                if fits is None:
                    break                         # wait for the byte after it (streams)
                if not fits:
                    self.stats.parse_errors += 1
                    m = None
            if m is None:
                pos += 1                          # resynchronise from the byte after this start
                continue
            pos += size
            self._classify(m, addr)
        if datagram:
            if pos < n:
                self.stats.parse_errors += 1      # truncated frame at the end of a datagram
            return
        if pos:
            del buf[:pos]
        if self._closed:
            self._rxbuf = bytearray()

    def _classify(self, m: MAVLinkMessage, addr: Any) -> None:
        if self._signing and not m.get_signed() and m.get_msgId() not in self._allow_unsigned:
            if self.mav.last_sig_reject is not None:    # signed, but refused: count the reason
                self._count_sig_reject()
            else:
                self.stats.dropped_unsigned += 1
            return
        # accepted
        unknown = isinstance(m, mavlink2.MAVLink_unknown)
        if unknown:           # a message id the dialect does not define: counted, its seq accounted below
            self.stats.unknown_messages += 1
            ids = self.stats.unknown_ids
            ids[m.get_msgId()] = ids.get(m.get_msgId(), 0) + 1
        else:
            if addr is not None:
                self.accepted_from(addr)
            self.stats.rx_messages += 1
        key = (m.get_srcSystem(), m.get_srcComponent())
        tr = self._streams.get(key)
        if tr is None:
            tr = self._streams[key] = SequenceTracker()
        lost0 = tr.counts.lost
        kind = tr.update(m.get_seq())
        st = self.stats
        st.rx_lost += tr.counts.lost - lost0
        if kind == "reordered":
            st.rx_reordered += 1
        elif kind == "duplicate":
            st.rx_duplicated += 1
        if self._tlog:
            self._tlog.write(m.get_msgbuf())
        for cb in (self._unknown_listeners if unknown else self._listeners):
            try:
                cb(m)
            except Exception as exc:   # a listener bug never stops the link; counted by kind
                self.errors.record("listener", exc)
        if not self._use_queue or unknown:
            return
        if self._queue.full():
            try:
                self._queue.get_nowait()
            except asyncio.QueueEmpty:
                pass
            self.stats.queue_overflow += 1
        self._queue.put_nowait(m)



class DatagramIntake:
    """UDP flood control (module docstring of ``transport``, "Flood control"): priority datagrams
    decoded at once, the others through a bounded backlog per sender, drained round robin within
    two token buckets. A base of the UDP links only."""

    def reset_flood_control(self) -> None:
        """Empty backlog and full token buckets (a new link)."""
        self._backlog: dict[Any, collections.deque] = {}
        self._backlog_len = 0
        self._drain_scheduled = False
        self._scratch = bytearray(65536)
        self._tokens = BULK_BURST
        self._ptokens = PRIORITY_BURST
        self._tokens_t = 0.0

    def clear_backlog(self) -> None:
        """Drop every queued datagram (the link closes)."""
        self._backlog.clear()
        self._backlog_len = 0

    def _refill(self) -> None:
        """Top up the two token buckets (backlog decodes, priority decodes) for the time passed."""
        now = self._loop.time() if self._loop is not None else self._tokens_t
        dt = max(0.0, now - self._tokens_t)
        self._tokens = min(BULK_BURST, self._tokens + dt * BULK_RATE_PER_S)
        self._ptokens = min(PRIORITY_BURST, self._ptokens + dt * PRIORITY_RATE_PER_S)
        self._tokens_t = now

    def _priority(self, data: bytes, addr: Any) -> None:
        """Decode a priority frame now, after its sender's queued frames (within the backlog's
        token budget; if some of them must still wait, the priority frame waits behind them, so
        one sender's frames keep their order). Beyond ``PRIORITY_RATE_PER_S`` (a flood of PINGs
        or heartbeats) priority frames queue like the others."""
        self._refill()
        if self._ptokens < 1.0:
            self._enqueue(data, addr)
            return
        self._ptokens -= 1.0
        q = self._backlog.get(addr)
        if q:
            n = min(len(q), BULK_BUDGET_PER_TICK, int(self._tokens))
            for _ in range(n):
                self.feed(q.popleft(), addr, datagram=True)
            self._tokens -= n
            self._backlog_len -= n
            if q:                  # still behind its sender's own frames: keep the order, wait in line
                self._enqueue(data, addr)
                return
            del self._backlog[addr]
        self.feed(data, addr, datagram=True)

    def _enqueue(self, data: bytes, addr: Any) -> None:
        q = self._backlog.get(addr)
        if q is None:
            if len(self._backlog) >= BULK_MAX_SENDERS:
                self.stats.shed += 1               # too many senders queued: drop, never grow
                return
            q = self._backlog[addr] = collections.deque()
        if len(q) >= BULK_BACKLOG_MAX:
            self.stats.shed += 1                   # full: the newest is dropped (tail drop)
            return
        self._backlog_len += 1
        q.append(data)

    def read_udp(self, limit: int = UDP_MAX_READS_PER_WAKEUP) -> int:
        """Move what the socket holds into the link: priority frames decoded now, the rest to
        the backlog. Cheap per datagram (a scratch buffer; a datagram that would be shed is
        never copied), so the socket is emptied faster than a flood fills it."""
        sock = self._udp_sock
        buf = self._scratch
        mv = memoryview(buf)
        prio = PRIORITY_MSG_IDS
        backlog = self._backlog
        n = 0
        while sock is not None and n < limit:
            try:
                nbytes, addr = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:           # e.g. ECONNREFUSED reported by ICMP; never fatal
                self.stats.tx_errors += 1
                break
            n += 1
            b0 = buf[0] if nbytes else 0
            if b0 == MAGIC_V2 and nbytes >= 10:
                mid = buf[7] | (buf[8] << 8) | (buf[9] << 16)
            elif b0 == MAGIC_V1 and nbytes >= 6:
                mid = buf[5]
            else:
                mid = -1
            if mid in prio:
                self._priority(bytes(mv[:nbytes]), addr)
                sock = self._udp_sock     # a listener may have closed the link
                continue
            q = backlog.get(addr)
            if q is not None and len(q) >= BULK_BACKLOG_MAX:
                self.stats.shed += 1
                continue
            self._enqueue(bytes(mv[:nbytes]), addr)
        return n

    def drain_backlog(self) -> None:
        """Decode backlog datagrams, round robin over senders, in slices of ``BULK_SLICE`` with
        the socket read in between (so the kernel's buffer does not overflow while we decode and
        a PING behind a flood is seen): at most ``BULK_BUDGET_PER_TICK`` per loop iteration and
        ``BULK_RATE_PER_S`` per second (a token bucket of ``BULK_BURST``), so a flood can take
        only a bounded share of the CPU."""
        self._drain_scheduled = False
        loop = self._loop
        self._refill()
        budget = min(BULK_BUDGET_PER_TICK, int(self._tokens))
        used = 0
        while used < budget and self._backlog and not self._closed:
            k = 0
            for addr in list(self._backlog):
                q = self._backlog[addr]
                self.feed(q.popleft(), addr, datagram=True)
                self._backlog_len -= 1
                k += 1
                if not q:
                    del self._backlog[addr]
                if k >= BULK_SLICE or used + k >= budget or self._closed:
                    break
            used += k
            self.read_udp()
        self._tokens -= used
        if self._backlog and not self._closed and loop is not None:
            self._drain_scheduled = True
            if self._tokens >= 1.0:
                loop.call_soon(self.drain_backlog)
            else:
                loop.call_later(BULK_SLICE / BULK_RATE_PER_S, self.drain_backlog)

