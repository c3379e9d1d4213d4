"""Shared fixtures: a free UDP port handed over safely, a run directory.

Ports: a program that can bind port 0 itself should (``udpin://127.0.0.1:0``, then read the
bound port back: ``slungload fly`` prints it, ``open_link`` has ``local_address``). For one that
cannot (MAVSDK's server listens on the port it is given), :func:`udp_port` reserves a port by
keeping a socket bound to it until :meth:`PortReservation.release` is called right before the
program binds it, and never hands out the same port twice in a session.
"""
from __future__ import annotations

import re
import socket
from pathlib import Path

import pytest

_HANDED_OUT: set[int] = set()


class PortReservation:
    """A UDP port on 127.0.0.1 held by a bound socket until :meth:`release`."""

    def __init__(self) -> None:
        while True:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
            if port not in _HANDED_OUT:
                break
            s.close()
        _HANDED_OUT.add(port)
        self._sock: socket.socket | None = s
        self.port = port

    def release(self) -> int:
        """Close the holding socket (just before the program binds the port); returns the port."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        return self.port


@pytest.fixture
def udp_port():
    """A :class:`PortReservation`; released at the end of the test if the test did not."""
    r = PortReservation()
    yield r
    r.release()


@pytest.fixture
def run_dir(tmp_path) -> Path:
    """An empty directory for a command's outputs (logs, history.csv, metrics.json, plots)."""
    d = tmp_path / "run"
    d.mkdir()
    return d


#: the bound address ``slungload fly`` prints on its start line: "... [local 127.0.0.1:PORT] ..."
LOCAL_ADDRESS = re.compile(r"\[local [^\]]*:(\d+)\]")


def bound_port(line: str) -> int | None:
    """The port of a ``[local HOST:PORT]`` mark in a command's output line, or None."""
    m = LOCAL_ADDRESS.search(line)
    return int(m.group(1)) if m else None
