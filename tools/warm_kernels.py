"""Compile every numba kernel that keeps an on-disk cache (``@njit(cache=True)``) once.

A fresh checkout has no cache: every process that steps the plant or runs Controller C's kernel then
compiles them itself (about 24 CPU-s for one ``slungload sim sim2``, against 2 s warm). The test suite
starts 3 workers and, from them, dozens of ``fly``, ``px4-sim``, ``serve`` and ``sim`` processes in its
first minute: on 2 cores those compiles at once starved the real-time flights of a fresh-clone CI run.
tests/conftest.py runs this once, before the workers start; later processes load the cache.

Covered: the plant's kernels (RK4 and the reference integrator's Jacobian), Controller C's kernel, the
compiled closed loop (fast loop) and the history row, through the flights that use them.

    python tools/warm_kernels.py
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def warm() -> float:
    """Run the workloads; returns the wall seconds it took."""
    from companion.cli import main
    from sim_bridge.plant.dynamics import Plant

    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as out:
        code = main(["sim", "sim2", "--no-plots", "--out", out])      # plant, Controller C, fast loop, history
        if code != 0:
            raise SystemExit(f"warm_kernels: slungload sim sim2 exited {code}")
    plant = Plant.from_toml(None, integrator="reference")       # the reference integrator's Jacobian
    plant.step(0.002, plant.hover_rpm())
    return time.monotonic() - t0


if __name__ == "__main__":
    print(f"warm_kernels: numba cache warm after {warm():.1f} s")
