"""Connection strings of the MAVLink transport: MAVSDK and pymavlink/MAVProxy spellings.

Both families parse to the same :class:`LinkAddress`, so a user can paste what
their ground station or script already uses:

=================================  =================================  ====================
MAVSDK style                       pymavlink / MAVProxy style         link
=================================  =================================  ====================
``udpin://HOST:PORT``              ``udpin:HOST:PORT``                bind and listen
``udp://HOST:PORT``, ``udp://:P``  ``udp:HOST:PORT``                  bind and listen
``udpout://HOST:PORT``             ``udpout:HOST:PORT``               send to HOST:PORT
``tcp://HOST:PORT``, ``tcpout://`` ``tcp:HOST:PORT``                  TCP client
``tcpin://HOST:PORT``              ``tcpin:HOST:PORT``                TCP server
``serial:///dev/ttyACM0:57600``    ``/dev/ttyACM0``, ``/dev/ttyACM0,57600``, ``COM3``  serial port
=================================  =================================  ====================

``udpout`` takes ``?local_port=P&local_host=H`` (MAVSDK style) to send from a
fixed port (PX4 SITL's offboard link sends to 14540 from 14580). A serial URL
without a baud rate uses the ``baud`` argument (the commands' ``--baud``,
default 57600).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

DEFAULT_BAUD = 57600

#: Every accepted form, listed in error messages.
ACCEPTED_FORMS = ("udpin://HOST:PORT", "udp://[HOST]:PORT", "udpout://HOST:PORT[?local_port=P]",
                  "tcp://HOST:PORT", "tcpout://HOST:PORT", "tcpin://HOST:PORT", "serial://DEVICE[:BAUD]",
                  "udpin:HOST:PORT", "udp:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "tcpin:HOST:PORT",
                  "DEVICE[,BAUD] (e.g. /dev/ttyACM0,57600 or COM3)")

_ALIASES = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpout": "tcp",
            "tcpin": "tcpin", "serial": "serial"}
_DEVICE_RE = re.compile(r"^(/dev/\S+|COM\d+|\\\\\.\\COM\d+)$", re.IGNORECASE)


@dataclass(frozen=True)
class LinkAddress:
    """A parsed connection string (see the module docstring)."""

    scheme: str
    host: str
    port: int
    local_host: str = "0.0.0.0"
    local_port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        s = f"{self.scheme}://{self.host}:{self.port}"
        if self.scheme == "udpout" and self.local_port:
            s += f"?local_port={self.local_port}"
        return s

    @property
    def bound_port(self) -> int | None:
        """The local port this link binds (udpin, tcpin, udpout with local_port), if any."""
        if self.scheme in ("udpin", "tcpin"):
            return self.port
        if self.scheme == "udpout" and self.local_port:
            return self.local_port
        return None


def _bad(url: object, why: str) -> ValueError:
    return ValueError(f"connection url {url!r}: {why}; accepted forms: {', '.join(ACCEPTED_FORMS)}")


def _baud(url: str, text: str) -> int:
    try:
        b = int(text)
    except ValueError:
        raise _bad(url, f"baud rate {text!r} is not an integer") from None
    if b <= 0:
        raise _bad(url, "baud rate must be positive")
    return b


def _serial(url: str, rest: str, baud: int) -> LinkAddress:
    dev, b = rest, None
    for sep in (",", ":"):
        head, s, tail = rest.rpartition(sep)
        if s and head and tail.isdigit():
            dev, b = head, tail
            break
    if not dev:
        raise _bad(url, "missing serial device")
    return LinkAddress("serial", "", 0, device=dev, baud=_baud(url, b) if b is not None else baud)


def parse_url(url: str, *, baud: int = DEFAULT_BAUD) -> LinkAddress:
    """Parse a connection string in MAVSDK or pymavlink style (table in the module docstring).

    Parameters
    ----------
    url : str
    baud : int
        Baud rate of a serial device given without one.

    Returns
    -------
    LinkAddress

    Raises
    ------
    ValueError
        Naming the string, what is wrong with it, and every accepted form.
    """
    if not isinstance(url, str) or not url.strip():
        raise _bad(url, "empty")
    url = url.strip()
    if "://" in url:
        scheme, rest = url.split("://", 1)
    elif _DEVICE_RE.match(url.split(",")[0]):
        return _serial(url, url, baud)
    elif ":" in url:
        scheme, rest = url.split(":", 1)
        if scheme.lower() not in _ALIASES:
            raise _bad(url, f"unknown scheme {scheme!r}")
        rest = rest.lstrip("/") if scheme.lower() != "serial" else rest
    else:
        raise _bad(url, "expected a scheme and HOST:PORT, or a serial device")
    kind = _ALIASES.get(scheme.lower())
    if kind is None:
        raise _bad(url, f"unknown scheme {scheme!r}")
    if kind == "serial":
        return _serial(url, rest, baud)
    parts = urlsplit(f"{kind}://{rest}")
    try:
        port = parts.port
    except ValueError as exc:
        raise _bad(url, str(exc)) from None
    if port is None:
        raise _bad(url, "missing :PORT")
    host = parts.hostname or ("0.0.0.0" if kind in ("udpin", "tcpin") else "127.0.0.1")
    query = parse_qs(parts.query)
    unknown = set(query) - {"local_port", "local_host"}
    if unknown:
        raise _bad(url, f"unknown option(s) {sorted(unknown)}")
    local_port = 0
    if "local_port" in query:
        if kind != "udpout":
            raise _bad(url, "local_port only applies to udpout")
        try:
            local_port = int(query["local_port"][0])
        except ValueError:
            raise _bad(url, "local_port is not an integer") from None
        if not 0 <= local_port <= 65535:
            raise _bad(url, "local_port out of range")
    local_host = query.get("local_host", ["0.0.0.0"])[0]
    return LinkAddress(kind, host, port, local_host=local_host, local_port=local_port)


def open_error_message(address: LinkAddress, exc: OSError) -> str:
    """One line naming the link, its port and a hint, for a socket/device that cannot open."""
    reason = exc.strerror or str(exc)
    if address.scheme == "serial":
        return f"cannot open {address} (device {address.device}): {reason}; is another program using it?"
    port = address.bound_port
    where = f"{address} (port {port})" if port is not None else f"{address} (port {address.port})"
    hint = ("is PX4 SITL or a ground station already using it? use --listen/--connect"
            if port is not None else "is anything listening there? use --listen/--connect")
    return f"cannot open {where}: {reason}; {hint}"
