"""The plant as PX4 SITL's simulator (`slungload px4-sim`): HIL_* over TCP 4560 + instance or serial."""
