"""px4-sim's true state for evaluation: ``slungload px4-sim --truth-csv FILE``.

A flight on PX4 SITL has no truth on the companion's side: ``fly`` sees PX4's estimate of the quadrotor and
its own camera estimate of the payload, so a residual swing measured there mixes the swing with the errors
of both estimates. px4-sim holds the plant, so it writes the true state, one row per ``period_s`` of
simulated time (default 10 ms, the companion's 100 Hz), stamped with PX4's clock (``t_s``: the time_usec
of the samples PX4 receives), which is the clock of fly's ``vehicle_t_s`` (``fly --clock vehicle``).

Columns (NED from px4-sim's home, SI units): ``t_s``, ``quad_x_m`` .. ``quad_z_m``, ``payload_x_m`` ..
``payload_z_m``, ``swing_angle_deg`` (eq. (3.49): the cable's angle from the NED z axis). Rows are
flushed every second of simulated time, so a killed run keeps what it had.
"""
from __future__ import annotations

from pathlib import Path

COLUMNS = ("t_s", "quad_x_m", "quad_y_m", "quad_z_m", "payload_x_m", "payload_y_m", "payload_z_m",
           "swing_angle_deg")


class TruthCsv:
    """Rows of the simulator's true state at most every ``period_s`` of simulated time."""

    def __init__(self, path: str | Path, period_s: float = 0.01):
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.path = Path(path)
        self.period_s = float(period_s)
        self._file = open(self.path, "w", encoding="utf-8", newline="")
        self._file.write(",".join(COLUMNS) + "\n")
        self._next_s = -float("inf")
        self._flush_s = 0.0
        self.rows = 0

    def record(self, sim) -> None:
        """After a step of ``sim`` (a :class:`sim_bridge.px4_sim.simulator.Px4Simulator`)."""
        t = (sim.time_usec + sim.px4_clock_offset_us) * 1e-6
        if t < self._next_s - 1e-9:
            return
        self._next_s = t + self.period_s
        s = sim.plant.state
        q, p = s.quad_position, s.payload_position
        self._file.write(f"{t:.6f},{q[0]:.5f},{q[1]:.5f},{q[2]:.5f},{p[0]:.5f},{p[1]:.5f},{p[2]:.5f},"
                         f"{sim.plant.swing_angle_deg():.5f}\n")
        self.rows += 1
        if t >= self._flush_s:
            self._file.flush()
            self._flush_s = t + 1.0

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_truth_csv(path: str | Path) -> dict:
    """The columns of a truth CSV as numpy arrays."""
    import numpy as np
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {c: np.atleast_1d(data[c]).astype(float) for c in COLUMNS}
