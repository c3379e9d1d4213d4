"""Controllers A-E: oscillation, position, attitude, allocation (ch. 3) and MPC (ch. 4)."""
