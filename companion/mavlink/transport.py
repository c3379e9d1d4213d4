"""The one asyncio MAVLink transport of slungload (vehicle and companion use it alike).

pymavlink has no asyncio API, so this module owns the sockets (asyncio
datagram/stream protocols, or a non-blocking serial file descriptor watched with
``loop.add_reader``) and feeds the received bytes to ``MAVLink.parse_char``.
Nothing here ever blocks the event loop, and nothing a peer sends can raise out
of the reader: malformed bytes, truncated frames, bad CRCs and rejected
signatures are counted in :class:`LinkStats` and skipped.

Connection URLs (the MAVSDK spellings, plus two options)
--------------------------------------------------------
``udpin://HOST:PORT``
    Bind HOST:PORT and listen; replies go to the last peer that sent an
    accepted message (as PX4 and MAVSDK do).
``udpout://HOST:PORT[?local_port=P][&local_host=H]``
    Send to HOST:PORT from an ephemeral local port, or from ``local_port`` if
    given. PX4 SITL's offboard link is ``udpout://127.0.0.1:14540?local_port=14580``
    (it sends to 14540 from 14580). Replies from anyone are accepted; replies
    keep going to HOST:PORT.
``tcp://HOST:PORT``
    TCP client.
``tcpin://HOST:PORT``
    TCP server; talks to the most recently connected client.
``serial:///dev/ttyACM0:921600``
    Serial port in raw 8N1 mode at the given baud (default 57600), via termios
    (POSIX); no pyserial needed.

UDP datagrams are parsed independently (the parser is reset at each datagram
boundary), so a truncated frame in one datagram cannot swallow the start of
the next one. Streams (TCP, serial) are parsed continuously.

Signing (MAVLink 2, ``signing_key``)
------------------------------------
With a 32-byte key every outgoing frame is signed (link id ``link_id``,
timestamp in 10 us units since 2015-01-01 as the MAVLink spec defines). Incoming
frames that are unsigned or carry a wrong signature or a replayed timestamp are
dropped and counted in ``stats.dropped_unsigned``, except the message ids
listed in ``allow_unsigned`` (default: none, so a signed link accepts nothing
unsigned). The HMAC is verified before the per-stream replay timestamp is
advanced, so a forged frame cannot lock a real sender out.

tlog
----
With ``tlog_path`` every frame sent or accepted is appended as a pymavlink
telemetry log record: 8-byte big-endian microseconds since the Unix epoch,
followed by the raw frame (``mavlogdump.py`` reads it).
"""
from __future__ import annotations

import asyncio
import math
import os
import socket
import struct
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable
from urllib.parse import parse_qs, urlsplit

from pymavlink.dialects.v20 import common as mavlink2

#: Seconds between 1970-01-01 and 2015-01-01 (the MAVLink signing epoch).
SIGNING_EPOCH_UNIX_S = 1420070400
#: Receive buffer requested for UDP sockets [bytes] and datagrams read per wake-up.
UDP_RCVBUF_BYTES = 1 << 20
UDP_MAX_READS_PER_WAKEUP = 512
#: Maximum number of messages buffered for ``recv`` before the oldest is dropped.
DEFAULT_QUEUE_SIZE = 4096

MAVLinkMessage = mavlink2.MAVLink_message


@dataclass
class LinkStats:
    """Counters of one link (all monotonically increasing).

    Attributes
    ----------
    rx_messages : messages decoded and accepted (delivered to ``recv``)
    rx_bytes : bytes received
    tx_messages, tx_bytes : frames sent
    tx_errors : frames the OS refused (transient socket errors; never raised)
    tx_no_peer : frames dropped because a udpin/tcpin link had no peer yet
    bad_crc : frames with a wrong checksum
    parse_errors : other malformed input (bad prefix, truncated frame, bad length...)
    dropped_unsigned : frames dropped because signing is on and they were
        unsigned or wrongly signed or replayed
    unknown_messages : well-formed frames of message ids not in the common dialect
    refused_nonfinite : outgoing messages refused because a float field was NaN/inf
    queue_overflow : received messages dropped because nobody read them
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
    unknown_messages: int = 0
    refused_nonfinite: int = 0
    queue_overflow: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class LinkAddress:
    """A parsed connection URL (see the module docstring)."""

    scheme: str
    host: str
    port: int
    local_host: str = "0.0.0.0"
    local_port: int = 0
    device: str = ""
    baud: int = 57600

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        s = f"{self.scheme}://{self.host}:{self.port}"
        if self.scheme == "udpout" and self.local_port:
            s += f"?local_port={self.local_port}"
        return s


def parse_url(url: str) -> LinkAddress:
    """Parse a connection URL.

    Parameters
    ----------
    url : str
        ``udpin://``, ``udpout://``, ``tcp://``, ``tcpin://`` or ``serial://``
        (see the module docstring). ``udp://`` is accepted as MAVSDK's legacy
        spelling of ``udpin://``.

    Returns
    -------
    LinkAddress

    Raises
    ------
    ValueError
        Naming the URL and what is wrong with it.
    """
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(f"connection url {url!r}: expected SCHEME://HOST:PORT "
                         "(udpin, udpout, tcp, tcpin, serial)")
    scheme, rest = url.split("://", 1)
    scheme = scheme.lower()
    if scheme == "udp":
        scheme = "udpin"
    if scheme == "serial":
        dev, _, baud = rest.rpartition(":")
        if not dev:
            dev, baud = rest, "57600"
        try:
            b = int(baud)
        except ValueError:
            raise ValueError(f"connection url {url!r}: baud rate {baud!r} is not an integer") from None
        if b <= 0:
            raise ValueError(f"connection url {url!r}: baud rate must be positive")
        return LinkAddress("serial", "", 0, device=dev, baud=b)
    if scheme not in ("udpin", "udpout", "tcp", "tcpin"):
        raise ValueError(f"connection url {url!r}: unknown scheme {scheme!r} "
                         "(use udpin, udpout, tcp, tcpin or serial)")
    parts = urlsplit(f"{scheme}://{rest}")
    try:
        port = parts.port
    except ValueError as exc:
        raise ValueError(f"connection url {url!r}: {exc}") from None
    if port is None:
        raise ValueError(f"connection url {url!r}: missing :PORT")
    host = parts.hostname or ("0.0.0.0" if scheme in ("udpin", "tcpin") else "127.0.0.1")
    query = parse_qs(parts.query)
    unknown = set(query) - {"local_port", "local_host"}
    if unknown:
        raise ValueError(f"connection url {url!r}: unknown option(s) {sorted(unknown)}")
    local_port = 0
    if "local_port" in query:
        if scheme != "udpout":
            raise ValueError(f"connection url {url!r}: local_port only applies to udpout")
        try:
            local_port = int(query["local_port"][0])
        except ValueError:
            raise ValueError(f"connection url {url!r}: local_port is not an integer") from None
        if not 0 <= local_port <= 65535:
            raise ValueError(f"connection url {url!r}: local_port out of range")
    local_host = query.get("local_host", ["0.0.0.0"])[0]
    return LinkAddress(scheme, host, port, local_host=local_host, local_port=local_port)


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


def signing_timestamp_now() -> int:
    """Current MAVLink signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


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
    """pymavlink's MAVLink with a signature check that verifies the HMAC *before*
    it advances the per-stream timestamp (pymavlink advances it first, so a
    forged frame with a future timestamp would lock the real sender out)."""

    def check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:  # noqa: N803 (pymavlink API)
        import hashlib
        s = self.signing
        if s.secret_key is None or len(msgbuf) < 13:
            return False
        h = hashlib.new("sha256")
        h.update(s.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        link_id = msgbuf[-13]
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        key = (link_id, srcSystem, srcComponent)
        last = s.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                return False  # replay
        elif timestamp + 6000 * 1000 < s.timestamp:
            return False  # a new stream more than a minute old
        s.stream_timestamps[key] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        return True


class _TlogWriter:
    """pymavlink-compatible telemetry log: ``>Q`` microseconds then the raw frame."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")

    def write(self, frame: bytes | bytearray) -> None:
        if self._f is None:
            return
        self._f.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


class MavlinkLink:
    """One MAVLink 2 link (common dialect). Create it with :func:`open_link`.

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
                 queue_size: int = DEFAULT_QUEUE_SIZE):
        for name, v in (("source_system", source_system), ("source_component", source_component)):
            if not (isinstance(v, int) and 0 <= v <= 255):
                raise ValueError(f"{name} must be an integer 0..255, got {v!r}")
        self.address = address
        self.mav = _MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.peer: Any = None
        if queue_size < 0:
            raise ValueError(f"queue_size must be >= 0, got {queue_size}")
        self._use_queue = queue_size > 0
        self._queue: asyncio.Queue = asyncio.Queue(maxsize=max(queue_size, 1))
        self._closed = False
        self._closed_event = asyncio.Event()
        self._transport: Any = None       # asyncio transport (tcp)
        self._udp_sock: socket.socket | None = None
        self._serial_fd: int | None = None
        self._tcp_server: Any = None
        self._listeners: list[Callable[[MAVLinkMessage], None]] = []
        self._tlog = _TlogWriter(tlog_path) if tlog_path else None
        self._signing = signing_key is not None
        self._allow_unsigned = frozenset(int(i) for i in allow_unsigned)
        if signing_key is not None:
            if not isinstance(signing_key, (bytes, bytearray)) or len(signing_key) != 32:
                raise ValueError("signing_key must be 32 bytes")
            s = self.mav.signing
            s.secret_key = bytes(signing_key)
            s.link_id = int(link_id) & 0xFF
            s.sign_outgoing = True
            s.timestamp = signing_timestamp_now()
            # Accept everything in the decoder; classify signed/unsigned here so it can be counted.
            s.allow_unsigned_callback = lambda _mav, _msgid: True

    # ------------------------------------------------------------------ sending
    @property
    def signing(self) -> bool:
        """True when this link signs outgoing and requires signed incoming frames."""
        return self._signing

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
        except Exception:  # struct.error on out-of-range ints etc.: the caller's bug, but never crash a loop
            self.stats.tx_errors += 1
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
        sch = self.address.scheme
        try:
            if sch in ("udpin", "udpout"):
                if self._udp_sock is None or self.peer is None:
                    self.stats.tx_no_peer += 1
                    return False
                self._udp_sock.sendto(frame, self.peer)
            elif sch in ("tcp", "tcpin"):
                if self._transport is None or self._transport.is_closing():
                    self.stats.tx_no_peer += 1
                    return False
                self._transport.write(frame)
            else:
                if self._serial_fd is None:
                    self.stats.tx_no_peer += 1
                    return False
                n = os.write(self._serial_fd, frame)
                if n != len(frame):
                    self.stats.tx_errors += 1
                    return False
            return True
        except (OSError, RuntimeError, AttributeError):
            self.stats.tx_errors += 1
            return False

    # ---------------------------------------------------------------- receiving
    def add_listener(self, callback: Callable[[MAVLinkMessage], None]) -> None:
        """Call ``callback(msg)`` synchronously for each accepted message (exceptions are swallowed)."""
        self._listeners.append(callback)

    def _reset_parser(self) -> None:
        mav = self.mav
        if mav.buf_len() > 0:
            self.stats.parse_errors += 1  # truncated frame at the end of a datagram
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def _feed(self, data: bytes, addr: Any = None, datagram: bool = False) -> None:
        """Parse received bytes; never raises."""
        self.stats.rx_bytes += len(data)
        mav = self.mav
        chunk: bytes = data
        guard = len(data) + 8
        while guard > 0:
            guard -= 1
            try:
                m = mav.parse_char(chunk)
            except Exception:
                self.stats.parse_errors += 1
                m = None
                if chunk == b"" and mav.buf_len() > 0:
                    # drop one byte and resynchronise
                    mav.buf_index += 1
                    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
                    chunk = b""
                    continue
            chunk = b""
            if m is None:
                break
            self._classify(m, addr)
        if datagram:
            self._reset_parser()

    def _classify(self, m: MAVLinkMessage, addr: Any) -> None:
        t = m.get_type()
        if t == "BAD_DATA":
            if "CRC" in str(getattr(m, "reason", "")):
                self.stats.bad_crc += 1
            else:
                self.stats.parse_errors += 1
            return
        if t.startswith("UNKNOWN"):
            self.stats.unknown_messages += 1
            return
        if self._signing and not m.get_signed() and m.get_msgId() not in self._allow_unsigned:
            self.stats.dropped_unsigned += 1
            return
        # accepted
        if addr is not None and self.address.scheme == "udpin":
            self.peer = addr
        self.stats.rx_messages += 1
        if self._tlog:
            self._tlog.write(m.get_msgbuf())
        for cb in self._listeners:
            try:
                cb(m)
            except Exception:
                pass
        if not self._use_queue:
            return
        if self._queue.full():
            try:
                self._queue.get_nowait()
            except asyncio.QueueEmpty:
                pass
            self.stats.queue_overflow += 1
        self._queue.put_nowait(m)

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

    @property
    def local_address(self) -> tuple | None:
        """(host, port) this link is bound to (udp / tcpin), if any."""
        if self._tcp_server is not None and self._tcp_server.sockets:
            return self._tcp_server.sockets[0].getsockname()[:2]
        if self._udp_sock is not None:
            return tuple(self._udp_sock.getsockname()[:2])
        if self._transport is not None:
            sock = self._transport.get_extra_info("sockname")
            return tuple(sock[:2]) if sock else None
        return None

    def close(self) -> None:
        """Close the socket/fd and the tlog; pending ``recv`` calls raise ConnectionError."""
        if self._closed:
            return
        self._closed = True
        self._closed_event.set()
        if self._transport is not None:
            try:
                self._transport.close()
            except Exception:
                pass
        if self._tcp_server is not None:
            self._tcp_server.close()
        if self._udp_sock is not None:
            try:
                asyncio.get_event_loop().remove_reader(self._udp_sock.fileno())
            except Exception:
                pass
            self._udp_sock.close()
            self._udp_sock = None
        if self._serial_fd is not None:
            try:
                asyncio.get_event_loop().remove_reader(self._serial_fd)
            except Exception:
                pass
            try:
                os.close(self._serial_fd)
            except OSError:
                pass
            self._serial_fd = None
        if self._tlog:
            self._tlog.close()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        self.close()


def _open_udp(link: "MavlinkLink", host: str, port: int, loop: asyncio.AbstractEventLoop) -> None:
    """Bind a non-blocking UDP socket and drain it from ``loop.add_reader``.

    All pending datagrams are read per readiness event (asyncio's datagram
    transport reads one per loop iteration, which drops bursts at high rates).
    """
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
    link._udp_sock = sock

    def _on_readable() -> None:
        for _ in range(UDP_MAX_READS_PER_WAKEUP):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:           # e.g. ECONNREFUSED reported by ICMP; never fatal
                link.stats.tx_errors += 1
                return
            link._feed(data, addr, datagram=True)

    loop.add_reader(sock.fileno(), _on_readable)


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, link: MavlinkLink):
        self.link = link

    def connection_made(self, transport) -> None:
        old = self.link._transport
        if old is not None and old is not transport and self.link.address.scheme == "tcpin":
            old.close()
        self.link._transport = transport
        self.link.peer = transport.get_extra_info("peername")
        self.link._reset_parser()

    def data_received(self, data: bytes) -> None:
        if self.link._transport is not None:
            self.link._feed(data, None, datagram=False)

    def connection_lost(self, exc) -> None:
        pass


def _open_serial_fd(device: str, baud: int) -> int:
    import termios
    name = f"B{baud}"
    if not hasattr(termios, name):
        raise ValueError(f"serial {device}: unsupported baud rate {baud}")
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        attrs = termios.tcgetattr(fd)
        iflag, oflag, cflag, lflag, ispeed, ospeed, cc = attrs
        iflag = 0
        oflag = 0
        lflag = 0
        cflag = termios.CS8 | termios.CREAD | termios.CLOCAL
        speed = getattr(termios, name)
        cc[termios.VMIN] = 0
        cc[termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])
    except Exception:
        os.close(fd)
        raise
    return fd


async def open_link(url: str, *, source_system: int, source_component: int,
                    signing_key: bytes | None = None, link_id: int = 0,
                    allow_unsigned: Iterable[int] = (), tlog_path: str | Path | None = None,
                    queue_size: int = DEFAULT_QUEUE_SIZE) -> MavlinkLink:
    """Open a MAVLink 2 link on ``url`` (see the module docstring for the URL forms).

    Parameters
    ----------
    url : str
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

    Returns
    -------
    MavlinkLink

    Raises
    ------
    ValueError
        Bad URL or key. ``OSError`` when the socket cannot be bound/connected.
    """
    address = parse_url(url)
    link = MavlinkLink(address, source_system=source_system, source_component=source_component,
                       signing_key=signing_key, link_id=link_id, allow_unsigned=allow_unsigned,
                       tlog_path=tlog_path, queue_size=queue_size)
    loop = asyncio.get_running_loop()
    try:
        if address.scheme == "udpin":
            _open_udp(link, address.host, address.port, loop)
        elif address.scheme == "udpout":
            peer_ip = (await loop.getaddrinfo(address.host, address.port, family=socket.AF_INET,
                                              type=socket.SOCK_DGRAM))[0][4][0]
            _open_udp(link, address.local_host, address.local_port, loop)
            link.peer = (peer_ip, address.port)
        elif address.scheme == "tcp":
            transport, _ = await loop.create_connection(lambda: _StreamProtocol(link),
                                                        address.host, address.port)
        elif address.scheme == "tcpin":
            link._tcp_server = await loop.create_server(lambda: _StreamProtocol(link),
                                                        address.host, address.port,
                                                        reuse_address=True)
        else:
            fd = _open_serial_fd(address.device, address.baud)
            link._serial_fd = fd

            def _on_readable():
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    link.stats.parse_errors += 1
                    return
                if data:
                    link._feed(data, None, datagram=False)

            loop.add_reader(fd, _on_readable)
    except BaseException:
        link.close()
        raise
    return link
