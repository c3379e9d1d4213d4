"""`slungload fly` against a real PX4 SITL on px4-sim (the tests/support/px4_sitl.py fixture's run), as the
real-PX4 flight tests start and fly it."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

#: PX4 in lockstep on px4-sim's clock as fast as it goes (the fixture's --speed)
SPEED = "max"
#: PX4's offboard-loss timeout: 3 s (default 1 s) for the real-time v1.13 build, where no pacing is possible
PARAMS = {"COM_OF_LOSS_T": 3.0}
#: upper bound of one command in wall seconds (a hung run, not a speed claim)
TIMEOUT_S = 400.0


def fly(run, schedule, log_dir, *extra: str, clock: str = "vehicle") -> tuple[subprocess.CompletedProcess, dict]:
    # PX4 held from fly's start until its banner: no vehicle time idled on the ground meanwhile (the runner)
    r = run.run_companion([sys.executable, "-m", "companion.cli", "fly", str(schedule), "--connect",
                           run.offboard_url, "--payload-link", run.payload_link_url, "--arm", "--land", "--clock",
                           clock, "--quiet", "--no-plots", "--log", str(log_dir), *extra],
                          capture=True, timeout_s=TIMEOUT_S)
    path = Path(log_dir) / "metrics.json"
    return r, (json.loads(path.read_text()) if path.exists() else {})


def start(factory, version: str = "1.17", speed: str = SPEED):
    return factory(version=version, params=PARAMS, speed=speed)
