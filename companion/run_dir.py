"""The one default output layout of ``sim``, ``hitl`` and ``fly``: ``runs/COMMAND-TARGET-...``.

A rerun never overwrites an earlier run's folder: the first free of ``NAME``, ``NAME-2``,
``NAME-3``, ... is used. A folder given explicitly (``--out``/``--log``) is used as given.
"""
from __future__ import annotations

import re
from pathlib import Path

#: Parent folder of the default run folders (relative to the working directory).
RUNS_ROOT = Path("runs")


def default_run_dir(command: str, *parts: str, root: str | Path = RUNS_ROOT) -> Path:
    """``root/COMMAND-PART-...``, numbered ``-2``, ``-3``, ... when that folder already exists."""
    name = "-".join([command, *(re.sub(r"[^A-Za-z0-9_.+]+", "_", str(p)) for p in parts if str(p))])
    base = Path(root) / name
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{name}-{n}")
    return path


def run_dir(explicit: str | Path | None, command: str, *parts: str) -> Path:
    """``explicit`` if given, else :func:`default_run_dir`."""
    return Path(explicit) if explicit else default_run_dir(command, *parts)
