"""The emulated PX4 vehicle behind MAVLink (`slungload serve`): telemetry, commands, services, mission, params, autopilot."""
