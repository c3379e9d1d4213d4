"""Exit codes of ``slungload sim``, ``hitl``, ``fly`` and ``check``: one table, one meaning each.

| code | name | meaning |
|---|---|---|
| 0 | OK | the schedule was flown to its end inside the envelope and the run is stable (``check``: the schedule passes) |
| 1 | FAILED | the flight could not be carried out: no vehicle heartbeat within the timeout, a command refused, the vehicle not armed, no OFFBOARD, an internal error, a shaped stop refused or the vehicle handed back moving (faster than 0.3 m/s, docs/reliability.md) |
| 2 | BAD_INPUT | bad input (a file, an option) or a schedule refused by the pre-flight check; nothing was flown |
| 3 | LINK_LOST | telemetry from the vehicle stopped; schedule stopped, HOLD commanded |
| 4 | MODE_LOST | the vehicle left OFFBOARD (pilot or failsafe); its reason (STATUSTEXT) and new mode are printed |
| 5 | REPLAN_REFUSED | a maneuver replanned in flight from the measured state failed the check; position held |
| 6 | ENVELOPE_BREACH | the in-flight envelope monitor saw a limit exceeded; HOLD (or LAND) commanded |
| 7 | UNSTABLE | the run ended but is not stable (``companion.metrics``: divergence, flip, a swing that never decays, ...) |
| 8 | COMPANION_STALLED | the companion itself stalled (its monotonic clock jumped), not the link |
| 130 | INTERRUPTED | Ctrl-C (SIGINT): position held, OFFBOARD left for HOLD |

When several apply, the first event that ended the flight decides (a breach that ends a flight is
reported as 6 even if the run is also unstable); ``UNSTABLE`` is given only to a run that
otherwise ended with 0.
"""
from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Process exit codes (module docstring for the table)."""

    OK = 0
    FAILED = 1
    BAD_INPUT = 2
    LINK_LOST = 3
    MODE_LOST = 4
    REPLAN_REFUSED = 5
    ENVELOPE_BREACH = 6
    UNSTABLE = 7
    COMPANION_STALLED = 8
    INTERRUPTED = 130


def table_markdown() -> str:
    """The exit-code table of the module docstring (Markdown), for docs and ``--help``."""
    lines = __doc__.split("\n")
    start = next(i for i, line in enumerate(lines) if line.startswith("| code"))
    end = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    return "\n".join(lines[start:end])


def with_stability(code: int, stable: bool) -> int:
    """``UNSTABLE`` for a run that otherwise ended OK but is not stable; ``code`` otherwise."""
    return int(ExitCode.UNSTABLE) if int(code) == ExitCode.OK and not stable else int(code)
