"""The one asyncio MAVLink transport of slungload (vehicle and companion use it alike).

pymavlink has no asyncio API, so this module owns the sockets (asyncio
stream protocols for TCP, non-blocking UDP sockets and serial ports watched with
``loop.add_reader``), frames the received bytes itself and hands each complete
frame to pymavlink's ``decode``. Nothing here ever blocks the event loop, and
nothing a peer sends can raise out of the reader: malformed bytes, truncated
frames, bad CRCs and rejected signatures are counted in :class:`LinkStats` and
skipped; an exception in a listener is counted by kind (``stats.errors``).

Connection strings
------------------
MAVSDK style (``udpin://``, ``udp://``, ``udpout://``, ``tcp://``, ``tcpin://``,
``serial://DEVICE:BAUD``) and pymavlink/MAVProxy style (``udpin:HOST:PORT``,
``udp:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, a bare serial device
``/dev/ttyACM0[,BAUD]``) parse to the same link; the table is in
:mod:`companion.mavlink.transport_url`. ``udpin`` replies to the last peer that
sent an accepted message (as PX4 and MAVSDK do); ``udpout`` sends to HOST:PORT from
an ephemeral port or ``?local_port=P``; ``tcpin`` talks to the latest client.
Serial ports are opened with pyserial (raw 8N1, what pymavlink uses). A link that
cannot open raises :class:`LinkOpenError` naming the URL and port with a hint.

One class per link kind, as pymavlink's ``mavfile`` family: :class:`MavlinkLink` holds what
they share (framing, signing, tlog, counters, :meth:`MavlinkLink.feed`, ``send``/``recv``);
:class:`UdpInLink`, :class:`UdpOutLink` (both :class:`UdpLink`, with the flood control),
:class:`TcpClientLink`, :class:`TcpServerLink` (both :class:`StreamLink`) and :class:`SerialLink`
own their socket or port and their peer. :func:`open_link` picks the class from the URL's
scheme (:data:`LINK_CLASSES`) and opens it.

Framing and resynchronisation
-----------------------------
The parser looks for a magic byte (0xFD MAVLink 2, 0xFE MAVLink 1), takes the
frame length from the header, and decodes the frame when it is complete. A frame
that fails (bad CRC, impossible header, bad signature) is
skipped by **one byte**: scanning starts again at the byte after its start, so a
truncated frame can never swallow the valid frame behind it. While a frame is
incomplete, the bytes already received are searched for a later complete frame
with a good CRC; if there is one, the incomplete frame was truncated and is
dropped (so on a quiet TCP or serial link the valid frame after a truncated one
is delivered at once, not when more bytes happen to arrive). UDP datagrams are
parsed independently: what is left incomplete at a datagram's end is dropped.
A frame of a message id the dialect (``companion.mavlink.dialect``: MAVLink's
``development``, as PX4 is built) does not define cannot have its CRC checked; it is
skipped whole when it ends where the input ends or another frame starts (else by one
byte, as above), counted in ``unknown_messages`` (``unknown_ids`` by id), and its
sequence number is accounted like any other frame's, so messages we cannot decode
never read as loss. Listeners added with ``unknown=True`` receive it as pymavlink's
``MAVLink_unknown`` (type ``UNKNOWN_<id>``).

Flood control
-------------
A UDP wake-up empties the socket cheaply (up to ``UDP_MAX_READS_PER_WAKEUP``
datagrams; the message id is read from the header). Datagrams whose first frame
is a HEARTBEAT, PING, SET_MODE or COMMAND_* are decoded at once, after their own
sender's queued frames (so one sender's frames are never reordered: signed streams
need their timestamps in order; if some must still wait, the priority frame waits
behind them). The others go to a bounded backlog per sender, decoded round robin
over senders in slices with the socket read in between: at most
``BULK_BUDGET_PER_TICK`` per event-loop iteration and ``BULK_RATE_PER_S`` per
second (token bucket), the newest being shed (``stats.shed``) when a sender's
backlog is full. Priority frames are themselves limited to ``PRIORITY_RATE_PER_S``
(beyond it, a flood of PINGs or heartbeats queues like the rest). Commands and PINGs
are thus answered under load, the CPU a flood takes is bounded, and so is memory.

Link accounting
---------------
Every accepted frame (decodable or not) updates a :class:`SequenceTracker` of its (system,
component) stream: lost, reordered and duplicated frames are counted separately
(``stats.rx_lost``, ``rx_reordered``, ``rx_duplicated``, and per stream in
:meth:`MavlinkLink.stream_counts`).

Signing (MAVLink 2, ``signing_key``)
------------------------------------
With a 32-byte key every outgoing frame is signed (link id ``link_id``,
timestamp in 10 us units since 2015-01-01). Incoming frames are accepted per the
MAVLink 2 signing specification (:func:`transport_frames.check_signed_frame`):
HMAC first (a wrong-key frame changes no state), then a frame more than a minute
ahead of our own clock is refused (it cannot lock anybody out), then the
timestamp must increase per (link id, system, component) stream -- one table per
key, shared by every link in the process, whatever socket a frame arrives on.
Unsigned, wrongly signed, replayed, stale and future frames are dropped and
counted (``stats.dropped_unsigned`` in total, ``sig_*`` by reason), except the
message ids in ``allow_unsigned``.

tlog
----
With ``tlog_path`` every frame sent or accepted is appended as a pymavlink
telemetry log record: 8-byte big-endian microseconds since the Unix epoch,
followed by the raw frame (``mavlogdump.py`` reads it). The stamp comes from
``tlog_clock`` (seconds since the epoch): wall time by default (real flights), or
a clock that follows the vehicle's time in lockstep runs
(:meth:`MavlinkLink.set_tlog_clock`), so log tools show the true flight duration.
"""
from __future__ import annotations

import asyncio
import math
import socket
import struct
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from companion.errors import SlungloadError
from companion.mavlink.dialect import mavlink2  # MAVLink's development dialect, as PX4 is built

from companion.mavlink.tasks import ErrorCounts
from companion.mavlink.transport_frames import (  # noqa: F401  (SIGNING_EPOCH_UNIX_S re-exported)
    SIGNING_EPOCH_UNIX_S, SequenceTracker, check_signed_frame, shared_streams, signing_timestamp_now,
)
from companion.mavlink.transport_rx import (  # noqa: F401  (the flood-control constants re-exported)
    BULK_BACKLOG_MAX, BULK_BUDGET_PER_TICK, BULK_BURST, BULK_MAX_SENDERS, BULK_RATE_PER_S, BULK_SLICE,
    PRIORITY_BURST, PRIORITY_MSG_IDS, PRIORITY_RATE_PER_S, UDP_MAX_READS_PER_WAKEUP, UDP_RCVBUF_BYTES, DatagramIntake,
    ReceivePath,
)
from companion.mavlink.transport_url import (  # noqa: F401  (re-exported: the transport's API)
    ACCEPTED_FORMS, DEFAULT_BAUD, LinkAddress, open_error_message, parse_url,
)

#: Maximum number of messages buffered for ``recv`` before the oldest is dropped.
DEFAULT_QUEUE_SIZE = 4096

MAVLinkMessage = mavlink2.MAVLink_message


@dataclass
class LinkStats:
    """Counters of one link (all monotonically increasing, except as noted).

    Attributes
    ----------
    rx_messages : messages decoded and accepted (delivered to ``recv``/listeners)
    rx_bytes : bytes received
    tx_messages, tx_bytes : frames sent
    tx_errors : frames the OS refused (transient socket errors; never raised)
    tx_no_peer : frames dropped because a udpin/tcpin link had no peer yet
    bad_crc : frames with a wrong checksum
    parse_errors : other malformed input (bad prefix run, truncated frame, impossible header)
    dropped_unsigned : frames dropped because signing is on and they were unsigned,
        wrongly signed, replayed, stale or too far in the future (sum of the ``sig_*``
        counters and the unsigned ones)
    sig_bad, sig_replay, sig_stale, sig_future : signed frames refused, by reason
    unknown_messages : frames of message ids not in the dialect (skipped whole, sequence counted)
    unknown_ids : those frames by message id, ``{id: count}``
    refused_nonfinite : outgoing messages refused because a float field was NaN/inf
    queue_overflow : received messages dropped because nobody read them
    shed : datagrams dropped from a full flood backlog (never commands or PINGs)
    rx_lost, rx_reordered, rx_duplicated : from sequence numbers, over all streams
        (``rx_lost`` decreases when a frame counted lost arrives late)
    errors : exceptions caught and carried on from, ``{"where:Kind": count}``
    """

    rx_messages: int = 0
    rx_bytes: int = 0
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0
    tx_no_peer: int = 0
    bad_crc: int = 0
    parse_errors: int = 0
    dropped_unsigned: int = 0
    sig_bad: int = 0
    sig_replay: int = 0
    sig_stale: int = 0
    sig_future: int = 0
    unknown_messages: int = 0
    unknown_ids: dict = field(default_factory=dict)
    refused_nonfinite: int = 0
    queue_overflow: int = 0
    shed: int = 0
    rx_lost: int = 0
    rx_reordered: int = 0
    rx_duplicated: int = 0
    errors: dict = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class LinkOpenError(SlungloadError, OSError):
    """A link that cannot open; ``str()`` is one line naming the URL, the port and a hint."""

    def __init__(self, address: LinkAddress, exc: OSError):
        super().__init__(exc.errno, open_error_message(address, exc))
        self.address = address

    def __str__(self) -> str:
        return self.strerror


def nonfinite_fields(msg: MAVLinkMessage) -> list[str]:
    """Names of the float fields of ``msg`` that are NaN or infinite.

    Parameters
    ----------
    msg : pymavlink message

    Returns
    -------
    list of str
        Empty when every float (and every float inside an array field) is finite.
    """
    bad = []
    for name in getattr(msg, "fieldnames", ()):
        v = getattr(msg, name, None)
        if isinstance(v, float):
            if not math.isfinite(v):
                bad.append(name)
        elif isinstance(v, (list, tuple)):
            if any(isinstance(x, float) and not math.isfinite(x) for x in v):
                bad.append(name)
    return bad


def parse_signing_key(text: str) -> bytes:
    """A 32-byte signing key from 64 hex digits, or from a file holding them (or 32 raw bytes).

    Raises
    ------
    ValueError
        When the text is neither 64 hex digits nor a readable key file.
    """
    s = text.strip()
    try:
        key = bytes.fromhex(s)
        if len(key) == 32:
            return key
    except ValueError:
        pass
    p = Path(s).expanduser()
    if p.is_file():
        raw = p.read_bytes()
        try:
            key = bytes.fromhex(raw.decode("ascii").strip())
        except (UnicodeDecodeError, ValueError):
            key = raw
        if len(key) == 32:
            return key
        raise ValueError(f"signing key file {p}: expected 64 hex digits or 32 bytes, got {len(key)} bytes")
    raise ValueError("signing key: expected 64 hex digits (32 bytes) or the path of a key file")


class _MAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink whose signature check follows the MAVLink 2 signing
    specification with one stream table per key (:func:`transport_frames.check_signed_frame`);
    the reason of the last refusal is kept for the counters."""

    streams = None
    last_sig_reject: str | None = None

    def check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:  # noqa: N803 (pymavlink API)
        s = self.signing
        if s.secret_key is None or self.streams is None:
            return False
        why = check_signed_frame(s.secret_key, self.streams, msgbuf, srcSystem, srcComponent)
        self.last_sig_reject = why
        if why is not None:
            return False
        ts = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        s.timestamp = max(s.timestamp, ts)   # the specification: follow the last accepted timestamp
        return True


class TlogWriter:
    """pymavlink-compatible telemetry log (a .tlog, as QGroundControl and ``mavlogdump.py`` read it):
    ``>Q`` microseconds then the raw frame. The project's one tlog writer (also ``sim_bridge.px4_sim.link``)."""

    #: the file is flushed at most this long after a frame was written [s] (wall time), so the log on disk (a
    #: log download's listing, a crash) is never more than this behind
    FLUSH_PERIOD_S = 1.0

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.time):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")
        self.clock = clock
        self._flushed_at_s = time.monotonic()

    def write(self, frame: bytes | bytearray) -> None:
        if self._f is None:
            return
        self._f.write(struct.pack(">Q", int(self.clock() * 1e6)) + bytes(frame))
        if time.monotonic() - self._flushed_at_s >= self.FLUSH_PERIOD_S:
            self.flush()

    def flush(self) -> None:
        """Everything written so far on disk (its size is what a log listing reports)."""
        if self._f is not None:
            self._f.flush()
        self._flushed_at_s = time.monotonic()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


class MavlinkLink(ReceivePath):
    """One MAVLink 2 link (development dialect, ``companion.mavlink.dialect``): the part every link
    kind shares, as pymavlink's ``mavfile`` is for its links. Open one with :func:`open_link`, which
    picks the subclass of the URL's scheme (:data:`LINK_CLASSES`: :class:`UdpInLink`,
    :class:`UdpOutLink`, :class:`TcpClientLink`, :class:`TcpServerLink`, :class:`SerialLink`).

    Here: the framing and classification of received bytes (:class:`ReceivePath`, :meth:`feed`),
    signing, the tlog, the counters, the receive queue and listeners, :meth:`send`. A subclass owns
    its socket or port and its peer bookkeeping: :meth:`open` (bind / connect), :meth:`transmit`
    (one frame out), :attr:`local_address` and :meth:`close_io`. A bare ``MavlinkLink`` has no socket
    (fuzzers and tests :meth:`feed` it): what it sends counts as ``tx_no_peer``.

    Attributes
    ----------
    mav : pymavlink MAVLink
        Encoder with our ``source_system`` / ``source_component``; build messages
        with ``link.mav.<name>_encode(...)`` and pass them to :meth:`send`.
    stats : LinkStats
    address : LinkAddress
    peer : tuple or None
        Where datagrams go (udp) or the connected stream's peer.
    """

    def __init__(self, address: LinkAddress, *, source_system: int, source_component: int,
                 signing_key: bytes | None = None, link_id: int = 0,
                 allow_unsigned: Iterable[int] = (), tlog_path: str | Path | None = None,
                 queue_size: int = DEFAULT_QUEUE_SIZE, tlog_clock: Callable[[], float] | None = None):
        for name, v in (("source_system", source_system), ("source_component", source_component)):
            if not (isinstance(v, int) and 0 <= v <= 255):
                raise ValueError(f"{name} must be an integer 0..255, got {v!r}")
        self.address = address
        self.mav = _MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.errors = ErrorCounts(self.stats.errors)
        self.peer: Any = None
        if queue_size < 0:
            raise ValueError(f"queue_size must be >= 0, got {queue_size}")
        self._use_queue = queue_size > 0
        self._queue: asyncio.Queue = asyncio.Queue(maxsize=max(queue_size, 1))
        self._closed = False
        self._closed_event = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._listeners: list[Callable[[MAVLinkMessage], None]] = []
        self._unknown_listeners: list[Callable[[MAVLinkMessage], None]] = []
        self._tlog = TlogWriter(tlog_path, tlog_clock or time.time) if tlog_path else None
        self._signing = signing_key is not None
        self._allow_unsigned = frozenset(int(i) for i in allow_unsigned)
        self._rxbuf = bytearray()
        self._streams: dict[tuple[int, int], SequenceTracker] = {}
        self._probe = mavlink2.MAVLink(None)
        if signing_key is not None:
            if not isinstance(signing_key, (bytes, bytearray)) or len(signing_key) != 32:
                raise ValueError("signing_key must be 32 bytes")
            s = self.mav.signing
            s.secret_key = bytes(signing_key)
            s.link_id = int(link_id) & 0xFF
            s.sign_outgoing = True
            s.timestamp = signing_timestamp_now()
            self.mav.streams = shared_streams(s.secret_key)
            # Accept everything in the decoder; classify signed/unsigned here so it can be counted.
            s.allow_unsigned_callback = lambda _mav, _msgid: True

    # -------------------------------------------------------------- the link kind's part
    async def open(self) -> None:
        """Bind or connect on the running loop (the subclass's socket or port); raises ``OSError``."""
        self._loop = asyncio.get_running_loop()
        await self.open_io(self._loop)

    async def open_io(self, loop: asyncio.AbstractEventLoop) -> None:
        """The subclass's bind / connect (a bare link has nothing to open)."""

    def transmit(self, frame: bytes) -> bool:
        """Hand one frame to the socket or port; False (``tx_no_peer`` counted) with nowhere to send it.
        May raise the OS's error (counted by :meth:`send` as ``tx_errors``)."""
        self.stats.tx_no_peer += 1
        return False

    @property
    def local_address(self) -> tuple | None:
        """(host, port) this link is bound to (udp / tcpin), if any."""
        return None

    def close_io(self) -> None:
        """Close the subclass's socket or port (errors counted, never raised)."""

    # ------------------------------------------------------------------ sending
    @property
    def signing(self) -> bool:
        """True when this link signs outgoing and requires signed incoming frames."""
        return self._signing

    def set_tlog_clock(self, clock: Callable[[], float]) -> None:
        """Stamp tlog records with ``clock()`` [s since the Unix epoch] from now on (lockstep runs:
        the start's wall time plus the vehicle's time, so log tools show the flight's true duration)."""
        if self._tlog is not None:
            self._tlog.clock = clock

    def flush_tlog(self) -> None:
        """The tlog's frames so far on disk (before a log listing reports its size)."""
        if self._tlog is not None:
            self._tlog.flush()

    def send(self, msg: MAVLinkMessage, *, allow_nonfinite: bool = False) -> bool:
        """Encode and send ``msg`` without blocking; never raises on socket errors.

        Parameters
        ----------
        msg : pymavlink message
        allow_nonfinite : bool
            Messages with a NaN/inf float field are refused (and counted in
            ``stats.refused_nonfinite``) unless this is True — for the few fields
            where MAVLink defines NaN as "unknown" (e.g. ODOMETRY covariances).

        Returns
        -------
        bool
            True when the frame was handed to the OS.
        """
        if self._closed:
            return False
        if not allow_nonfinite and nonfinite_fields(msg):
            self.stats.refused_nonfinite += 1
            return False
        if self._signing:
            s = self.mav.signing
            s.timestamp = max(s.timestamp, signing_timestamp_now())
        try:
            frame = msg.pack(self.mav)
        except Exception as exc:  # struct.error on out-of-range ints etc.: the caller's bug, but never crash a loop
            self.stats.tx_errors += 1
            self.errors.record("pack", exc)
            return False
        self.mav.seq = (self.mav.seq + 1) % 256
        ok = self._write(frame)
        if ok:
            self.stats.tx_messages += 1
            self.stats.tx_bytes += len(frame)
            if self._tlog:
                self._tlog.write(frame)
        return ok

    def send_raw(self, data: bytes) -> bool:
        """Send raw bytes as they are (tests use this to inject malformed input)."""
        return self._write(bytes(data))

    def _write(self, frame: bytes) -> bool:
        try:
            return self.transmit(frame)
        except Exception as exc:   # OSError, serial.SerialException...: transient, counted
            self.stats.tx_errors += 1
            self.errors.record("write", exc)
            return False

    # ---------------------------------------------------------------- receiving
    def add_listener(self, callback: Callable[[MAVLinkMessage], None], unknown: bool = False) -> None:
        """Call ``callback(msg)`` synchronously for each accepted message (exceptions are counted
        by kind in ``stats.errors`` as ``listener:Kind`` and never stop the link); with ``unknown``
        also for each frame of a message id the dialect does not define (a ``MAVLink_unknown``)."""
        self._listeners.append(callback)
        if unknown:
            self._unknown_listeners.append(callback)

    def remove_listener(self, callback: Callable[[MAVLinkMessage], None]) -> None:
        """Stop calling ``callback`` (added by :meth:`add_listener`); unknown callbacks are ignored."""
        for listeners in (self._listeners, self._unknown_listeners):
            if callback in listeners:
                listeners.remove(callback)

    def stream_counts(self) -> dict[str, dict[str, int]]:
        """Sequence accounting per ``"SYSID/COMPID"`` stream: received, lost, reordered, duplicated."""
        return {f"{k[0]}/{k[1]}": asdict(t.counts) for k, t in sorted(self._streams.items())}

    async def recv(self, timeout: float | None = None) -> MAVLinkMessage:
        """Next accepted message.

        Raises
        ------
        asyncio.TimeoutError
            When ``timeout`` seconds pass without a message.
        ConnectionError
            When the link is closed and no message is left.
        """
        if self._closed and self._queue.empty():
            raise ConnectionError(f"link {self.address} is closed")
        if timeout is None:
            getter = asyncio.ensure_future(self._queue.get())
            closer = asyncio.ensure_future(self._closed_event.wait())
            done, _ = await asyncio.wait({getter, closer}, return_when=asyncio.FIRST_COMPLETED)
            if getter in done:
                closer.cancel()
                return getter.result()
            getter.cancel()
            raise ConnectionError(f"link {self.address} is closed")
        return await asyncio.wait_for(self._queue.get(), timeout)

    def recv_nowait(self) -> MAVLinkMessage | None:
        """Next accepted message, or None if none is waiting."""
        try:
            return self._queue.get_nowait()
        except asyncio.QueueEmpty:
            return None

    def __aiter__(self):
        return self

    async def __anext__(self) -> MAVLinkMessage:
        try:
            return await self.recv()
        except ConnectionError:
            raise StopAsyncIteration from None

    # ----------------------------------------------------------------- lifetime
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Close the socket/port and the tlog; pending ``recv`` calls raise ConnectionError."""
        if self._closed:
            return
        self._closed = True
        self._closed_event.set()
        self.close_io()
        if self._tlog:
            self._tlog.close()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        self.close()

    def _close_quietly(self, obj: Any) -> None:
        """Stop watching ``obj``'s descriptor and close it (a UDP socket, a serial port); errors counted."""
        loop = self._loop
        try:
            if loop is not None and not loop.is_closed():
                loop.remove_reader(obj.fileno())
        except Exception as exc:
            self.errors.record("close", exc)
        try:
            obj.close()
        except Exception as exc:
            self.errors.record("close", exc)


class UdpLink(DatagramIntake, MavlinkLink):
    """A non-blocking UDP socket drained from ``loop.add_reader``, with flood control.

    Up to ``UDP_MAX_READS_PER_WAKEUP`` datagrams are read per readiness event
    (asyncio's datagram transport reads one per loop iteration, which drops
    bursts at high rates); priority ones are decoded at once, the rest through
    the bounded backlog (module docstring, "Flood control"). Datagrams go to :attr:`peer`.
    """

    def __init__(self, address: LinkAddress, **kw):
        super().__init__(address, **kw)
        self._udp_sock: socket.socket | None = None
        self.reset_flood_control()

    def bind(self, host: str, port: int, loop: asyncio.AbstractEventLoop) -> None:
        """Bind the socket to ``host:port`` and watch it."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # no SO_REUSEADDR: a second process on the same port must fail loudly, not share it
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
            except OSError:
                pass
            sock.setblocking(False)
            sock.bind((host, port))
        except BaseException:
            sock.close()
            raise
        self._udp_sock = sock
        loop.add_reader(sock.fileno(), self._on_readable)

    def _on_readable(self) -> None:
        self.read_udp()
        if self._backlog and not self._drain_scheduled:
            self.drain_backlog()

    def transmit(self, frame: bytes) -> bool:
        if self._udp_sock is None or self.peer is None:
            return super().transmit(frame)
        self._udp_sock.sendto(frame, self.peer)
        return True

    @property
    def local_address(self) -> tuple | None:
        return tuple(self._udp_sock.getsockname()[:2]) if self._udp_sock is not None else None

    def close_io(self) -> None:
        self.clear_backlog()
        if self._udp_sock is not None:
            self._close_quietly(self._udp_sock)
            self._udp_sock = None


class UdpInLink(UdpLink):
    """``udpin``: bound to HOST:PORT; replies to the last peer that sent an accepted message (as PX4 and
    MAVSDK do)."""

    async def open_io(self, loop: asyncio.AbstractEventLoop) -> None:
        self.bind(self.address.host, self.address.port, loop)

    def accepted_from(self, addr: Any) -> None:
        self.peer = addr


class UdpOutLink(UdpLink):
    """``udpout``: sends to HOST:PORT (resolved once) from an ephemeral port or ``?local_port=P``."""

    async def open_io(self, loop: asyncio.AbstractEventLoop) -> None:
        a = self.address
        peer_ip = (await loop.getaddrinfo(a.host, a.port, family=socket.AF_INET, type=socket.SOCK_DGRAM))[0][4][0]
        self.bind(a.local_host, a.local_port, loop)
        self.peer = (peer_ip, a.port)


class _StreamProtocol(asyncio.Protocol):
    """One TCP connection's asyncio protocol: tells its link (:class:`StreamLink`) what happens."""

    def __init__(self, link: "StreamLink"):
        self.link = link

    def connection_made(self, transport) -> None:
        self.link.stream_connected(transport)

    def data_received(self, data: bytes) -> None:
        self.link.stream_received(data)

    def connection_lost(self, exc) -> None:
        pass


class StreamLink(MavlinkLink):
    """A TCP link: an asyncio stream transport, whose bytes are framed across reads."""

    def __init__(self, address: LinkAddress, **kw):
        super().__init__(address, **kw)
        self._transport: Any = None       # the connected stream's asyncio transport

    def stream_connected(self, transport) -> None:
        """A connection is up: it carries the link from now on (a new stream starts at a frame boundary)."""
        self._transport = transport
        self.peer = transport.get_extra_info("peername")
        self.reset_parser()

    def stream_received(self, data: bytes) -> None:
        if self._transport is not None:
            self.feed(data, None, datagram=False)

    def transmit(self, frame: bytes) -> bool:
        if self._transport is None or self._transport.is_closing():
            return super().transmit(frame)
        self._transport.write(frame)
        return True

    @property
    def local_address(self) -> tuple | None:
        if self._transport is None:
            return None
        sock = self._transport.get_extra_info("sockname")
        return tuple(sock[:2]) if sock else None

    def close_io(self) -> None:
        if self._transport is not None:
            try:
                self._transport.close()
            except Exception as exc:
                self.errors.record("close", exc)


class TcpClientLink(StreamLink):
    """``tcp``: a TCP client connected to HOST:PORT."""

    async def open_io(self, loop: asyncio.AbstractEventLoop) -> None:
        await loop.create_connection(lambda: _StreamProtocol(self), self.address.host, self.address.port)


class TcpServerLink(StreamLink):
    """``tcpin``: a TCP server on HOST:PORT that talks to its latest client (an older one is closed)."""

    def __init__(self, address: LinkAddress, **kw):
        super().__init__(address, **kw)
        self._tcp_server: Any = None

    async def open_io(self, loop: asyncio.AbstractEventLoop) -> None:
        self._tcp_server = await loop.create_server(lambda: _StreamProtocol(self), self.address.host,
                                                    self.address.port, reuse_address=True)

    def stream_connected(self, transport) -> None:
        old = self._transport
        if old is not None and old is not transport:
            old.close()
        super().stream_connected(transport)

    @property
    def local_address(self) -> tuple | None:
        if self._tcp_server is not None and self._tcp_server.sockets:
            return self._tcp_server.sockets[0].getsockname()[:2]
        return super().local_address

    def close_io(self) -> None:
        super().close_io()
        if self._tcp_server is not None:
            self._tcp_server.close()


def _open_serial(device: str, baud: int):
    """A pyserial port in raw 8N1, non-blocking (``timeout=0``), as pymavlink opens it."""
    import serial   # pyserial

    try:
        return serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0,
                             bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                             stopbits=serial.STOPBITS_ONE, rtscts=False, dsrdtr=False, xonxoff=False)
    except serial.SerialException as exc:
        err = exc.errno if isinstance(getattr(exc, "errno", None), int) else None
        raise OSError(err, getattr(exc, "strerror", None) or str(exc)) from None
    except ValueError as exc:
        raise ValueError(f"serial {device}: {exc}") from None


class SerialLink(MavlinkLink):
    """A serial device (pyserial, raw 8N1) watched with ``loop.add_reader``; its peer is the device."""

    def __init__(self, address: LinkAddress, **kw):
        super().__init__(address, **kw)
        self._serial: Any = None          # pyserial Serial

    async def open_io(self, loop: asyncio.AbstractEventLoop) -> None:
        self._serial = _open_serial(self.address.device, self.address.baud)
        self.peer = self.address.device
        loop.add_reader(self._serial.fileno(), self._on_readable)

    def _on_readable(self) -> None:
        ser = self._serial
        if ser is None:
            return
        try:
            data = ser.read(max(1, ser.in_waiting))
        except Exception as exc:   # device gone, EIO on a closed pty: counted, link stays
            self.errors.record("serial-read", exc)
            try:
                self._loop.remove_reader(ser.fileno())
            except Exception as exc2:
                self.errors.record("serial-read", exc2)
            return
        if data:
            self.feed(data, None, datagram=False)

    def transmit(self, frame: bytes) -> bool:
        if self._serial is None:
            return super().transmit(frame)
        n = self._serial.write(frame)
        if n is not None and n != len(frame):
            self.stats.tx_errors += 1
            return False
        return True

    def close_io(self) -> None:
        if self._serial is not None:
            self._close_quietly(self._serial)
            self._serial = None


#: The link class of each scheme of :func:`companion.mavlink.transport_url.parse_url`.
LINK_CLASSES: dict[str, type[MavlinkLink]] = {
    "udpin": UdpInLink, "udpout": UdpOutLink, "tcp": TcpClientLink, "tcpin": TcpServerLink, "serial": SerialLink,
}


async def open_link(url: str, *, source_system: int, source_component: int,
                    signing_key: bytes | None = None, link_id: int = 0,
                    allow_unsigned: Iterable[int] = (), tlog_path: str | Path | None = None,
                    queue_size: int = DEFAULT_QUEUE_SIZE, baud: int = DEFAULT_BAUD,
                    tlog_clock: Callable[[], float] | None = None) -> MavlinkLink:
    """Open a MAVLink 2 link on ``url`` (see the module docstring for the URL forms).

    Parameters
    ----------
    url : str
        MAVSDK or pymavlink style connection string (``transport_url``).
    source_system, source_component : int
        Our MAVLink identity (0..255).
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key; when given, outgoing frames are signed and
        unsigned/wrongly signed incoming frames are dropped (``stats.dropped_unsigned``).
    link_id : int
        Signing link id.
    allow_unsigned : iterable of int
        Message ids accepted unsigned even when signing is on (default none).
    tlog_path : path, optional
        Append every sent/accepted frame to this pymavlink tlog.
    queue_size : int
        Receive queue length; the oldest message is dropped when full. 0: no
        queue at all (messages only reach :meth:`MavlinkLink.add_listener`
        callbacks, synchronously, as they are parsed; ``recv`` then never returns).
    baud : int
        Baud rate of a serial device given without one (``--baud``).
    tlog_clock : callable, optional
        Seconds since the Unix epoch for tlog stamps (default wall time).

    Returns
    -------
    MavlinkLink

    Raises
    ------
    ValueError
        Bad URL or key. :class:`LinkOpenError` (an ``OSError``) when the socket
        or device cannot be bound/connected: one line with the URL, port and a hint.
    """
    address = parse_url(url, baud=baud)
    link = LINK_CLASSES[address.scheme](
        address, source_system=source_system, source_component=source_component, signing_key=signing_key,
        link_id=link_id, allow_unsigned=allow_unsigned, tlog_path=tlog_path, queue_size=queue_size,
        tlog_clock=tlog_clock)
    try:
        await link.open()
    except OSError as exc:
        link.close()
        raise LinkOpenError(address, exc) from None
    except BaseException:
        link.close()
        raise
    return link
