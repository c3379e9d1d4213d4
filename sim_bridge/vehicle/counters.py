"""The simulated vehicle's event counters, one named field each (reported by ``serve``'s status line and tests)."""
from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(slots=True)
class VehicleCounters:
    """What the vehicle counted since it started (each an event count; ``as_dict()`` for reports)."""

    commands: int = 0                  # COMMAND_LONG / COMMAND_INT handled
    commands_unsupported: int = 0      # answered MAV_RESULT_UNSUPPORTED
    commands_denied_input: int = 0     # refused for a bad parameter before reaching the handler
    ignored_other_target: int = 0      # addressed to another system / component
    setpoints_rejected: int = 0        # offboard setpoints refused (reason in ``last_reject_reason``)
    handler_errors: int = 0            # a message handler raised (``last_error``)
    listener_errors: int = 0
    overruns: int = 0                  # real-time ticks that could not keep up
    plant_errors: int = 0
    tick_errors: int = 0
    telemetry_errors: int = 0
    ftp_naks: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
