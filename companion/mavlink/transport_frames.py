"""Pieces of the MAVLink transport that follow the wire specification (pure, no I/O).

* :func:`frame_extent` -- where a MAVLink 1/2 frame starting at a byte ends
  (header length, payload length, CRC, signature block), for a parser that
  resynchronises from the byte after a bad frame's start.
* :class:`SigningStreams` -- MAVLink 2 signing timestamps per (link id, system,
  component) stream, shared by every link that uses one key (so a frame replayed
  on another socket is still a replay), with the acceptance rules of the MAVLink 2
  message-signing specification (mavlink.io, "Message Signing"): a stream's
  timestamps must increase; a new stream more than a minute behind our clock is
  refused; and a frame more than :data:`SIGNING_FUTURE_LIMIT` ahead of our own
  clock is refused *before* it can move any state, so a correctly signed frame
  from a peer with a wrong clock locks nobody out.
* :class:`SequenceTracker` -- lost, reordered and duplicated frames per stream
  from the 8-bit MAVLink sequence number.
"""
from __future__ import annotations

import hashlib
import hmac
import threading
import time
import weakref
from dataclasses import dataclass, field

#: Seconds between 1970-01-01 and 2015-01-01 (the MAVLink signing epoch).
SIGNING_EPOCH_UNIX_S = 1420070400
#: Signing timestamp units per second (10 us units).
SIGNING_UNITS_PER_S = 100_000
#: A new stream may start at most this far behind our clock (the specification's one minute) [s].
SIGNING_NEW_STREAM_MAX_AGE_S = 60.0
#: A signed frame may be at most this far ahead of our own clock [s]; further is refused.
SIGNING_FUTURE_LIMIT = 60.0

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_LEN_V1 = 6
HEADER_LEN_V2 = 10
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01


def signing_timestamp_now() -> int:
    """Current MAVLink signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * SIGNING_UNITS_PER_S)


def frame_extent(buf, pos: int) -> int | None:
    """Total length of the frame whose magic byte is at ``buf[pos]``.

    Returns
    -------
    int or None
        The frame length in bytes, ``None`` when the header is not complete yet,
        or ``-1`` when the header is impossible (unknown incompatibility flags).
    """
    n = len(buf) - pos
    magic = buf[pos]
    if magic == MAGIC_V2:
        if n < 3:
            return None
        flags = buf[pos + 2]
        if flags & ~IFLAG_SIGNED:
            return -1
        return HEADER_LEN_V2 + buf[pos + 1] + 2 + (SIGNATURE_LEN if flags & IFLAG_SIGNED else 0)
    if n < 2:
        return None
    return HEADER_LEN_V1 + buf[pos + 1] + 2


def msg_id_of(frame) -> int | None:
    """Message id of a frame from its header (``None`` if too short)."""
    if len(frame) >= HEADER_LEN_V2 and frame[0] == MAGIC_V2:
        return frame[7] | (frame[8] << 8) | (frame[9] << 16)
    if len(frame) >= HEADER_LEN_V1 and frame[0] == MAGIC_V1:
        return frame[5]
    return None


class SigningStreams:
    """Per-stream signing timestamps ``{(link_id, sysid, compid): timestamp}`` of one key."""

    def __init__(self) -> None:
        self.timestamps: dict[tuple[int, int, int], int] = {}
        self.lock = threading.Lock()


_STREAMS: "weakref.WeakValueDictionary[bytes, SigningStreams]" = weakref.WeakValueDictionary()
_STREAMS_LOCK = threading.Lock()


def shared_streams(secret_key: bytes) -> SigningStreams:
    """The stream table of ``secret_key``, shared by every live link signing with it."""
    tag = hashlib.sha256(b"slungload-streams" + bytes(secret_key)).digest()
    with _STREAMS_LOCK:
        s = _STREAMS.get(tag)
        if s is None:
            s = SigningStreams()
            _STREAMS[tag] = s
        return s


def check_signed_frame(secret_key: bytes, streams: SigningStreams, frame, src_system: int,
                       src_component: int, now: int | None = None) -> str | None:
    """Verify a signed MAVLink 2 frame; on success record its timestamp.

    The order is what keeps a forged or ill-timed frame from changing state:
    the HMAC first (a wrong key changes nothing), then the clock window, then
    the stream's last timestamp, and only then is the timestamp stored.

    Returns
    -------
    None when accepted, else the reason: ``"bad signature"``, ``"future"``
    (more than :data:`SIGNING_FUTURE_LIMIT` ahead of our clock), ``"replay"``
    (not newer than the stream's last), ``"stale"`` (a new stream more than a
    minute behind our clock).
    """
    if len(frame) < HEADER_LEN_V2 + 2 + SIGNATURE_LEN:
        return "bad signature"
    digest = hashlib.sha256(bytes(secret_key) + bytes(frame[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(frame[-6:])):
        return "bad signature"
    link_id = frame[-13]
    ts = int.from_bytes(bytes(frame[-12:-6]), "little")
    now = signing_timestamp_now() if now is None else now
    if ts > now + int(SIGNING_FUTURE_LIMIT * SIGNING_UNITS_PER_S):
        return "future"
    key = (link_id, src_system, src_component)
    with streams.lock:
        last = streams.timestamps.get(key)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts < now - int(SIGNING_NEW_STREAM_MAX_AGE_S * SIGNING_UNITS_PER_S):
            return "stale"
        streams.timestamps[key] = ts
    return None


@dataclass
class StreamCounts:
    """Sequence-number accounting of one (system, component) stream."""

    received: int = 0
    lost: int = 0
    reordered: int = 0
    duplicated: int = 0


@dataclass
class SequenceTracker:
    """Lost, reordered and duplicated frames of one stream from MAVLink's 8-bit ``seq``.

    A frame ``d = seq - expected (mod 256)`` ahead with ``d < 128`` advances the
    stream and counts ``d`` frames as lost (for now). A frame behind the stream
    (``d >= 128``) is a duplicate when that ``seq`` was already seen within the
    last 128, else a late (reordered) frame, which is taken back out of ``lost``.
    """

    counts: StreamCounts = field(default_factory=StreamCounts)
    _next: int | None = None
    _seen: list = field(default_factory=lambda: [False] * 256)

    def update(self, seq: int) -> str:
        """Account one frame; returns ``"in-order"``, ``"gap"``, ``"reordered"`` or ``"duplicate"``."""
        c = self.counts
        seq &= 0xFF
        if self._next is None:
            self._next = (seq + 1) & 0xFF
            self._mark(seq)
            c.received += 1
            return "in-order"
        d = (seq - self._next) & 0xFF
        if d < 128:
            c.received += 1
            c.lost += d
            for k in range(d):            # the skipped ones are unseen
                self._seen[(self._next + k) & 0xFF] = False
            self._mark(seq)
            self._next = (seq + 1) & 0xFF
            return "gap" if d else "in-order"
        if self._seen[seq]:
            c.duplicated += 1
            return "duplicate"
        c.received += 1
        self._seen[seq] = True
        if c.lost > 0:
            c.lost -= 1
        c.reordered += 1
        return "reordered"

    def _mark(self, seq: int) -> None:
        self._seen[seq] = True
        self._seen[(seq + 128) & 0xFF] = False   # forget what is half a cycle old
