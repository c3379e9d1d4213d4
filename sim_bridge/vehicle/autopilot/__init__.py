"""The emulated PX4 autopilot of the simulated vehicle (pure logic, no I/O).

``core`` holds :class:`EmulatedAutopilot` (modes, commands, failsafes);
``px4_position``, ``px4_attitude``, ``px4_rate`` and ``px4_cascade`` are PX4's
multicopter controllers, ``smoothing`` the auto-mode trajectory generator,
``modes`` the navigator's tasks (mission, Return, orbit), ``land_detector``
PX4's land detector, ``thesis`` the thesis's cascade (Table 3.2), and
``setpoints`` the decoding of offboard MAVLink setpoints.
"""
from sim_bridge.vehicle.autopilot.core import CASCADES, POSITION_MODES, SUPPORTED_MODES, Cascade, EmulatedAutopilot
from sim_bridge.vehicle.autopilot.setpoints import (
    AT_ATTITUDE, AT_PITCH_RATE, AT_ROLL_RATE, AT_THROTTLE, AT_THRUST_BODY, AT_YAW_RATE, PT_AX, PT_AY, PT_AZ,
    PT_FORCE, PT_VX, PT_VY, PT_VZ, PT_X, PT_Y, PT_YAW, PT_YAW_RATE, PT_Z, SETPOINT_LIMITS, SEV_CRITICAL, SEV_INFO,
    SEV_NOTICE, SEV_WARNING, STREAM_PERIOD_S, STREAM_WINDOW_S, ActuatorSetpoint, AttitudeSetpoint, Event,
    PositionSetpoint, SetpointRejected, decode_actuator_target, decode_attitude_target, decode_position_target,
)
from sim_bridge.vehicle.autopilot.setpoints import (  # noqa: E402
    ACTUATOR_INPUTS, LOCKSTEP_REFUSAL, decode_actuator_mixer_input,
)

__all__ = [n for n in dir() if not n.startswith("_")]
