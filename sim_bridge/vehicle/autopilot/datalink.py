"""The links PX4 supervises: the ground station (NAV_DLL_ACT) and manual control (NAV_RCL_ACT). No I/O.

PX4 (v1.17, measured on the SITL binary and read in its source):

* the MAVLink receiver counts a ground station as present while its newest HEARTBEAT of type
  MAV_TYPE_GCS is at most 2.5 s old (``telemetry_status`` HEARTBEAT_TIMEOUT_US);
* commander declares "Connection to ground station lost" when that presence is older than
  COM_DL_LOSS_T (10 s), so about 12.5 s after the last heartbeat, and "GCS connection regained" at the
  next one. Before the first heartbeat the station counts as lost, without a message;
* with NAV_DLL_ACT > 0 a ground station is a pre-arm requirement ("Preflight Fail: No connection to
  the GCS"), and its loss while armed is a failsafe: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm
  (not while the user's mode is Land). Return and Land first hold for COM_FAIL_ACT_T (5 s: "Failsafe
  activated: entering Hold for 5 seconds"); the action then runs even if the station came back meanwhile,
  and lasts until the user changes mode or the vehicle disarms.
* manual control (MANUAL_CONTROL from a joystick, COM_RC_IN_MODE 1..3) is lost COM_RC_LOSS_T (0.5 s)
  after its newest message; once it has been present, its loss while armed is the NAV_RCL_ACT
  failsafe (same values and the same Hold first), except in the modes COM_RCL_EXCEPT names
  (bit 0 Mission, 1 Hold, 2 Offboard). Measured: sticks stopped in POSCTL 3.4 m from home, "Failsafe
  activated: entering Hold for 5 seconds", then Return at 4 m (2 x NAV_ACC_RAD) and a landing at home.
"""
from __future__ import annotations

from dataclasses import dataclass

#: PX4's telemetry_status HEARTBEAT_TIMEOUT_US: a ground station counts as present this long after its heartbeat
HEARTBEAT_TIMEOUT_S = 2.5
#: NAV_DLL_ACT -> the failsafe's action (0 disabled; 4, PX4's retired "CASA" value, reads as 2)
NAV_DLL_ACTIONS = {1: "HOLD", 2: "RTL", 3: "LAND", 4: "RTL", 5: "TERMINATE", 6: "DISARM"}
#: actions PX4 delays by COM_FAIL_ACT_T, holding meanwhile
DELAYED_ACTIONS = ("RTL", "LAND")
#: COM_RCL_EXCEPT bits: modes in which a manual-control loss is ignored
RCL_EXCEPT_BITS = {"MISSION": 1, "HOLD": 2, "OFFBOARD": 4}


class GcsLink:
    """Presence of a ground station from its heartbeats' vehicle times."""

    def __init__(self):
        self.last_heartbeat_s: float | None = None
        self.lost = True                 # PX4: no ground station until the first heartbeat

    def heartbeat(self, t_s: float) -> str | None:
        """A ground-station HEARTBEAT at ``t_s``; PX4's text when this ends a loss."""
        regained = self.lost and self.last_heartbeat_s is not None
        self.last_heartbeat_s = t_s
        self.lost = False
        return "GCS connection regained" if regained else None

    def update(self, t_s: float, loss_timeout_s: float) -> str | None:
        """PX4's text when the station is declared lost at ``t_s`` (COM_DL_LOSS_T = ``loss_timeout_s``)."""
        if self.lost or self.last_heartbeat_s is None:
            return None
        if t_s - (self.last_heartbeat_s + HEARTBEAT_TIMEOUT_S) > loss_timeout_s:
            self.lost = True
            return "Connection to ground station lost"
        return None


class ManualControlLink:
    """Presence of manual control (PX4's ``manual_control_signal_lost``) from the sticks' vehicle times."""

    def __init__(self):
        self.last_s: float | None = None
        self.lost = False                # never present: not "lost" (PX4 ignores what it never had)

    def received(self, t_s: float) -> str | None:
        regained = self.lost
        self.last_s = t_s
        self.lost = False
        return "Manual control regained" if regained else None

    def present(self, t_s: float, loss_timeout_s: float) -> bool:
        return self.last_s is not None and not self.lost and t_s - self.last_s <= loss_timeout_s

    def update(self, t_s: float, loss_timeout_s: float) -> str | None:
        """PX4's text when manual control is declared lost at ``t_s`` (COM_RC_LOSS_T = ``loss_timeout_s``)."""
        if self.lost or self.last_s is None or t_s - self.last_s <= loss_timeout_s:
            return None
        self.lost = True
        return "Manual control lost"


def rc_loss_ignored(mode: str, except_bits: int) -> bool:
    """True when COM_RCL_EXCEPT exempts ``mode`` from the manual-control-loss failsafe."""
    return bool(int(except_bits) & RCL_EXCEPT_BITS.get(mode, 0))


@dataclass
class PendingFailsafe:
    """A datalink-loss failsafe that has triggered: ``action`` due at ``due_s`` (holding until then)."""

    action: str
    due_s: float
    done: bool = False


def failsafe_delay_s(action: str, fail_act_delay_s: float) -> float:
    """PX4's hold before a failsafe action: COM_FAIL_ACT_T for Return and Land, none for the others."""
    return fail_act_delay_s if action in DELAYED_ACTIONS and fail_act_delay_s > 0 else 0.0


def failsafe_for(nav_dll_act: int, t_s: float, fail_act_delay_s: float) -> PendingFailsafe | None:
    """The failsafe NAV_DLL_ACT (or NAV_RCL_ACT: the same values) asks for when its link is lost at
    ``t_s`` (None: disabled)."""
    action = NAV_DLL_ACTIONS.get(int(nav_dll_act))
    if action is None:
        return None
    return PendingFailsafe(action, t_s + failsafe_delay_s(action, fail_act_delay_s))
