"""The quadrotor-slung-load plant (thesis ch. 3, Algorithm 3): dynamics kernel, plant, parameters, payload noise, gantry."""
