"""pymavlink's command-line log tools (mavlogdump.py, mavsummarize.py, ...) as the tests run them."""
from __future__ import annotations

import re
import sys
from pathlib import Path


def tool(name: str) -> list[str]:
    """The command line that runs pymavlink's script ``name`` with this interpreter."""
    path = Path(sys.executable).parent / name
    assert path.exists(), f"pymavlink tool {name} not installed next to {sys.executable}"
    return [sys.executable, str(path)]


def mmss(text: str, label: str) -> int:
    """Seconds of the first ``LABEL m:ss`` in ``text``."""
    m = re.search(label + r"\s*:?\s*(\d+):(\d+)", text)
    assert m, text
    return int(m.group(1)) * 60 + int(m.group(2))
