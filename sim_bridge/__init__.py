"""The simulated vehicle: quadrotor-slung-load plant, emulated PX4 autopilot and MAVLink server."""
