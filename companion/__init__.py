"""Companion-computer side of slungload: shaping, trajectories, scheduling, control, estimation, MAVLink client."""
