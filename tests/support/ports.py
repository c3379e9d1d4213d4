"""The port a program bound itself, read back from its output (see tests/conftest.py on ports)."""
from __future__ import annotations

import re
import subprocess
import time


#: the bound address ``slungload fly`` prints on its start line: "... [local 127.0.0.1:PORT] ..."
LOCAL_ADDRESS = re.compile(r"\[local [^\]]*:(\d+)\]")


def bound_port(line: str) -> int | None:
    """The port of a ``[local HOST:PORT]`` mark in a command's output line, or None."""
    m = LOCAL_ADDRESS.search(line)
    return int(m.group(1)) if m else None


def serve_bound_port(proc: subprocess.Popen, timeout_s: float = 60.0) -> int:
    """The port a ``slungload serve --listen udpin://127.0.0.1:0`` process bound, from its ``link:`` line
    (read from its text stdout; the lines read are lost to the caller). ``timeout_s`` only bounds a hung
    start (a blocked readline is not interrupted, but a dead process ends it with EOF)."""
    seen = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if "link:" in line and (port := bound_port(line)):
            return port
    raise AssertionError("serve printed no bound port:\n" + "".join(seen))
