"""What the simulated vehicle's message handlers use of the vehicle: :class:`VehicleContext`.

The command table (``sim_bridge.vehicle.commands``), the mission and parameter services
(``sim_bridge.vehicle.services``) and the telemetry builders (``sim_bridge.vehicle.telemetry``) are called by
:class:`sim_bridge.vehicle.vehicle.SimVehicle` and act on it. They see it only through this Protocol, so
none of them imports the vehicle module (which imports them); ``SimVehicle`` satisfies it
structurally. The list is exactly what they read or call, no more: the emulated PX4
(``autopilot``), the plant's ``state``, the counters, the mission and parameter stores, the
map projection (PX4's ``map_projection``, ``geo``), and the send paths (STATUSTEXT, a requested
message, MAV_CMD_SET/GET_MESSAGE_INTERVAL).

Types only: nothing here runs.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from companion.geo import GeoReference
    from companion.mavlink.transport import MavlinkLink
    from companion.params import VehicleParams
    from sim_bridge.vehicle.autopilot import EmulatedAutopilot
    from sim_bridge.vehicle.battery import Battery, SitlBattery
    from sim_bridge.vehicle.counters import VehicleCounters
    from sim_bridge.vehicle.mission import MissionProtocol
    from sim_bridge.vehicle.params import ParamStore
    from sim_bridge.plant.dynamics import Plant


class VehicleSettings(Protocol):
    """The part of ``sim_bridge.vehicle.vehicle.VehicleConfig`` the handlers read."""
    #: home (latitude [deg], longitude [deg], altitude AMSL [m])
    home: tuple[float, float, float]
    system_id: int


class MissionCursor(Protocol):
    """The part of ``sim_bridge.vehicle.services.MissionService`` the command table calls."""

    def set_current(self, seq: int) -> bool: ...


class VehicleContext(Protocol):
    """The vehicle as the command table, the services and the telemetry builders see it."""
    vehicle: VehicleParams
    config: VehicleSettings
    autopilot: EmulatedAutopilot
    plant: Plant
    params: ParamStore
    missions: MissionProtocol
    mission_service: MissionCursor
    geo: GeoReference
    #: simulated time [s]
    time_s: float
    #: event counters (commands, commands_unsupported, plant_errors, ...)
    counters: VehicleCounters
    #: motor commands of the last tick [RPM]
    rpm_cmd: np.ndarray
    #: quadrotor acceleration of the last tick [m/s^2]
    accel_m_s2: np.ndarray
    #: the last LANDING_TARGET sent (MAV_CMD_REQUEST_MESSAGE resends it), or None
    last_landing_target: object | None

    @property
    def battery(self) -> Battery | SitlBattery: ...

    def booted(self, stage: str = "prearm") -> bool: ...

    def running_links(self) -> list[MavlinkLink]: ...

    def can_send(self, name: str | None) -> bool: ...

    def send_message(self, link: MavlinkLink, name: str) -> None: ...

    def statustext(self, severity: int, text: str, link: MavlinkLink | None = None) -> None: ...

    def set_message_interval(self, link: MavlinkLink, msg_id: float, interval_us: float) -> int: ...

    def message_interval(self, link: MavlinkLink, name: str | None) -> float | None | bool: ...
