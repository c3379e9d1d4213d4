"""Settings and outcome of one offboard flight (``companion.mavlink.flight``): config, result, exit codes.

Exit codes (``FlightResult.exit_code``): :class:`companion.exitcodes.ExitCode`, the one table of what
each means (0 OK to 8 COMPANION_STALLED, 130 INTERRUPTED).
"""
from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence, TextIO

import numpy as np

from companion.errors import SlungloadError
from companion.exitcodes import ExitCode
from companion.params import VehicleParams
from companion.vision.options import DEFAULT_ESTIMATOR, DEFAULT_MEASUREMENT

if TYPE_CHECKING:        # annotations only: the flight's modules import this one
    from companion.control.gains import ControllerGains
    from companion.mavlink.link import Telemetry
    from companion.vision.camera_model import CameraConfig
    from companion.vision.source import FrameSource


class OutputLevel(StrEnum):
    """What the companion sends PX4 (``fly --output``); a member equals its string (``"attitude"``).

    ``setpoint``: SET_POSITION_TARGET_LOCAL_NED, PX4's cascade flies it; ``attitude``: SET_ATTITUDE_TARGET
    from the companion's controller; ``actuator``: PX4 v1.13's control group 0 as its mixer reads it (roll,
    pitch, yaw, thrust); ``motors``: per-motor commands in group 0 (a passthrough mixer, ``serve``), never the
    default."""

    SETPOINT = "setpoint"
    ATTITUDE = "attitude"
    ACTUATOR = "actuator"
    MOTORS = "motors"


#: the output levels' names, in order (argparse choices)
OUTPUTS = tuple(level.value for level in OutputLevel)

#: the codes of companion/exitcodes.py the sequence itself uses (the gates use ExitCode directly)
EXIT_OK, EXIT_FAILED, EXIT_LINK_LOST, EXIT_MODE_LOST, EXIT_INTERRUPTED = (
    int(ExitCode.OK), int(ExitCode.FAILED), int(ExitCode.LINK_LOST), int(ExitCode.MODE_LOST),
    int(ExitCode.INTERRUPTED))


@dataclass(frozen=True)
class FlightConfig:
    """Settings of one offboard flight (see ``companion.mavlink.flight``); frozen: a changed setting is a new
    config (``dataclasses.replace``), so the flight reads the same settings from start to end."""

    vehicle: VehicleParams
    output: OutputLevel = OutputLevel.SETPOINT        # a plain string is taken and checked
    controller: str = "C"
    rate_hz: float = 100.0
    gains: ControllerGains | None = None
    model_scale: float = 0.9
    arm: bool = False
    land: bool = False
    #: With ``land``: how long to wait for the vehicle to report ON_GROUND and disarm [s] (flight clock).
    land_timeout_s: float = 120.0
    #: ``arm`` on the ground: AUTO.TAKEOFF first; its time limit and the hover before OFFBOARD [s]
    takeoff_timeout_s: float = 60.0
    takeoff_settle_s: float = 3.0
    hold_s: float = 2.0
    #: stop shaped (companion.mavlink.flight_stop) at the end of a schedule ending moving, on a first
    #: Ctrl-C, on a refused replan and on a breach with on_breach = "STOP"; False: hold at once, as before
    shaped_stop: bool = True
    #: the period the stop is shaped for: "closed_loop", the swing mode of the companion's closed loop
    #: (companion.closed_loop_mode; at --output setpoint, where PX4's cascade closes it, the schedule's), or
    #: "schedule", the schedule's own period (the pendulum's unless adapted)
    stop_target: str = "closed_loop"
    duration_s: float | None = None
    prestream_s: float = 0.5
    link_timeout_s: float = 0.5
    camera_max_stale_s: float = 0.5
    camera_filter_tau_s: float = 0.125
    #: Camera images instead of LANDING_TARGET angles: an opened ``companion.vision.source.FrameSource``
    #: and the camera file (``CameraConfig``) it was calibrated with; frames are detected and estimated
    #: by ``companion.vision.pipeline.ImagePayloadSource`` (``camera_measurement``, ``camera_estimator``).
    camera_source: FrameSource | None = None
    camera: CameraConfig | None = None
    camera_measurement: str = DEFAULT_MEASUREMENT
    camera_estimator: str = DEFAULT_ESTIMATOR
    #: optional ``hook(image, detection, t_s)`` for each camera frame used (e.g. ``CameraVideo.add``)
    camera_frame_hook: Callable[[np.ndarray, Any, float], None] | None = None
    heartbeat_timeout_s: float = 10.0
    #: ``arm`` on the ground: longest wait for the vehicle to be ready to arm (system status, pre-arm
    #: checks, home, GPS fix; ``companion.mavlink.autopilot.readiness_missing``) and for arming to stop
    #: being TEMPORARILY_REJECTED [s] (flight clock, and wall clock)
    ready_timeout_s: float = 60.0
    status: bool = True
    status_stream: TextIO | None = None
    shaper_period_s: float | None = None
    plan_from_measured_acceleration: bool = False
    telemetry_rates_hz: dict | None = None
    label: str = "flight"
    #: Optional ``gate(telemetry) -> bool`` deciding the tick at which the schedule's t = 0 is (used by
    #: ``slungload hitl`` to start exactly at the simulated scenario's initial state); default: the
    #: first tick with telemetry newer than the OFFBOARD confirmation.
    start_gate: Callable[[Telemetry], bool] | None = None
    #: Stream the history to this CSV as it is recorded (``companion.flightlog.RowLog``: whole lines,
    #: flushed at least every ``history_flush_s``), so a flight of any length keeps constant memory and
    #: a killed process leaves its rows; None: the history is kept in memory.
    history_path: str | Path | None = None
    history_flush_s: float = 0.5
    #: fly a schedule that fails the pre-flight check anyway (``--force``); replans are then not checked
    force: bool = False
    #: velocity the pre-flight check plans maneuver 1 from when it is due at t = 0 (a scenario's start) [m/s]
    check_start_velocity_m_s: Sequence[float] | None = None
    #: ``output = "actuator"``: the PX4 v1.13 mixer geometry the vehicle flies with
    #: (``companion.mavlink.output_mapping.PX4_GEOMETRIES``; quad_w: v1.13 SITL iris)
    px4_mixer: str = "quad_w"
    #: how long to wait for the vehicle's PX4 parameters at connect [s] (wall clock)
    param_timeout_s: float = 0.6

    def __post_init__(self):
        if self.output not in OUTPUTS:
            raise ValueError(f"--output must be one of {', '.join(OUTPUTS)}, got {self.output!r}")
        object.__setattr__(self, "output", OutputLevel(self.output))
        for name in ("rate_hz", "link_timeout_s", "camera_max_stale_s", "land_timeout_s", "ready_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        from companion.mavlink.output_mapping import PX4_GEOMETRIES
        if self.px4_mixer not in PX4_GEOMETRIES:
            raise ValueError(f"--mixer must be one of {', '.join(PX4_GEOMETRIES)}, got {self.px4_mixer!r}")
        if not (self.hold_s >= 0):
            raise ValueError(f"hold_s must be >= 0, got {self.hold_s!r}")


def flight_default(name: str) -> Any:
    """:class:`FlightConfig`'s default of its field ``name``: the one place a flight's defaults are written
    (``fly``'s and ``hitl``'s argparse options and ``hitl``'s options read theirs here)."""
    f = FlightConfig.__dataclass_fields__[name]
    if f.default is MISSING:
        raise KeyError(f"FlightConfig.{name} has no default")
    return f.default


def stop_default() -> str:
    """``--stop``'s default (``fly``, ``hitl``): ``"shaped"`` as ``FlightConfig.shaped_stop`` is, else ``"hold"``."""
    return "shaped" if flight_default("shaped_stop") else "hold"


@dataclass
class FlightResult:
    """What a flight did: exit code and reason, its history and statistics."""

    exit_code: int
    reason: str
    history: dict[str, np.ndarray]
    jitter: dict[str, float]
    link: dict[str, Any]
    counters: dict[str, Any]
    events: list[tuple[float, str]] = field(default_factory=list)
    final_mode: str = "UNKNOWN"
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None     # wall-clock duration of Flight.run [s]
    #: the safety gates' record (``FlightGuard.metrics``: pre-flight report, replans, margins, ...)
    safety: dict[str, Any] = field(default_factory=dict)


class FlightAbort(SlungloadError):
    """End the flight early with exit ``code`` (raised by a pre-flight check, a monitor or the sequence);
    ``code`` is a :class:`~companion.exitcodes.ExitCode` (an ``int``: it compares and formats as the number)."""

    def __init__(self, code: int, reason: str):
        super().__init__(reason)
        self.code: ExitCode = ExitCode(int(code))
        self.reason = reason
