"""The companion's flight against a vehicle in one process (`slungload hitl`): emulated or real PX4 SITL."""
