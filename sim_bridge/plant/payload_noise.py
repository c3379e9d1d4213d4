"""Payload measurement noise of thesis sec. 3.2.1 / 3.4.3, replayable across controllers.

The thesis adds zero-mean Gaussian noise to the payload position (sigma
0.005 m) and velocity (sigma 0.02 m/s) seen by the controllers, pre-generates
one set for every time step, reuses it for every controller compared, and
passes it through a discretised first-order low-pass filter with cutoff
31.8 Hz (sec. 3.2.1, sec. 3.4.3). Here the sequence is a function of the seed
and the time only: the white samples of block ``b`` come from
``numpy.random.default_rng([seed, b + 1])`` and the filter state is carried
across blocks, so any controller asking for time ``t`` gets the same value,
whatever the order of its queries.

Filter (exact zero-order-hold discretisation of ``1 / (1 + s / (2 pi f_c))``
at the sample rate ``f_s``)::

    y[k] = a y[k-1] + (1 - a) x[k],   a = exp(-2 pi f_c / f_s)

``sigma_*`` are the standard deviations of the white samples ``x`` (as the
thesis states them, before filtering); the filtered noise has the smaller
standard deviation ``sigma sqrt((1 - a) / (1 + a))`` (0.316 sigma at the
defaults) and lag-one autocorrelation ``a``. The filter starts in its
stationary distribution. Between samples the noise is interpolated linearly,
as the thesis's MATLAB did for ode15s.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any

import numpy as np

from companion.control.interface import Measurement

BLOCK = 4096          # samples per generated block
_CACHE_BLOCKS = 64    # blocks kept in memory (each 4096 x 6 floats)


def _get(state: Any, name: str):
    try:
        return getattr(state, name)
    except AttributeError:
        return state[name]


class PayloadMeasurementNoise:
    """Seeded, low-pass filtered Gaussian noise on the payload position and velocity.

    Parameters
    ----------
    seed : int
        Seed of the sequence (>= 0); the same seed replays the same noise.
    sigma_position_m : float
        Standard deviation of the white position noise before filtering [m].
    sigma_velocity_m_s : float
        Standard deviation of the white velocity noise before filtering [m/s].
    cutoff_hz : float
        Cutoff of the first-order low-pass filter [Hz] (thesis: 31.8).
    sample_rate_hz : float
        Rate of the noise samples [Hz].
    enabled : bool
        False: measurements are exact (one switch).
    """

    def __init__(self, seed: int = 0, sigma_position_m: float = 0.005, sigma_velocity_m_s: float = 0.02,
                 cutoff_hz: float = 31.8, sample_rate_hz: float = 1000.0, enabled: bool = True):
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
        for name, v, positive in (("sigma_position_m", sigma_position_m, False),
                                  ("sigma_velocity_m_s", sigma_velocity_m_s, False),
                                  ("cutoff_hz", cutoff_hz, True), ("sample_rate_hz", sample_rate_hz, True)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
                    or (positive and v == 0):
                raise ValueError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {v!r}")
        self.seed = int(seed)
        self.sigma_position_m = float(sigma_position_m)
        self.sigma_velocity_m_s = float(sigma_velocity_m_s)
        self.cutoff_hz = float(cutoff_hz)
        self.sample_rate_hz = float(sample_rate_hz)
        self.enabled = bool(enabled)
        self.pole = math.exp(-2.0 * math.pi * self.cutoff_hz / self.sample_rate_hz)
        self._sigmas = np.array([self.sigma_position_m] * 3 + [self.sigma_velocity_m_s] * 3)
        self._blocks: OrderedDict[int, np.ndarray] = OrderedDict()
        self._ends: list[np.ndarray] = []      # filter output at the end of blocks 0, 1, ...

    # -- statistics of the filtered sequence --------------------------------
    @property
    def filter_gain(self) -> float:
        """Ratio of filtered to white standard deviation, ``sqrt((1 - a) / (1 + a))``.

        Stationary variance of the first-order low pass ``y_k = a y_{k-1} + (1 - a) w_k``
        that the thesis applies to its noise (sec. 3.4.3, 31.8 Hz cut-off).
        """
        a = self.pole
        return math.sqrt((1.0 - a) / (1.0 + a))

    @property
    def filtered_sigma_position_m(self) -> float:
        """Standard deviation of the filtered position noise [m]."""
        return self.sigma_position_m * self.filter_gain

    @property
    def filtered_sigma_velocity_m_s(self) -> float:
        """Standard deviation of the filtered velocity noise [m/s]."""
        return self.sigma_velocity_m_s * self.filter_gain

    # -- generation ------------------------------------------------------------
    def _initial_output(self) -> np.ndarray:
        rng = np.random.default_rng([self.seed, 0])
        return rng.standard_normal(6) * self._sigmas * self.filter_gain

    def _make_block(self, b: int) -> np.ndarray:
        from scipy.signal import lfilter

        while len(self._ends) < b:                 # boundary states are generated in order
            self._make_block(len(self._ends))
        y_prev = self._initial_output() if b == 0 else self._ends[b - 1]
        white = np.random.default_rng([self.seed, b + 1]).standard_normal((BLOCK, 6)) * self._sigmas
        a = self.pole
        y, _ = lfilter([1.0 - a], [1.0, -a], white, axis=0, zi=(a * y_prev)[None, :])
        if len(self._ends) == b:
            self._ends.append(y[-1].copy())
        self._blocks[b] = y
        self._blocks.move_to_end(b)
        while len(self._blocks) > _CACHE_BLOCKS:
            self._blocks.popitem(last=False)
        return y

    def _sample(self, k: int) -> np.ndarray:
        b, i = divmod(k, BLOCK)
        blk = self._blocks.get(b)
        if blk is None:
            blk = self._make_block(b)
        return blk[i]

    def samples(self, n: int, start: int = 0) -> np.ndarray:
        """Filtered samples ``start .. start + n - 1`` as an (n, 6) array: position [m] x3, velocity [m/s] x3."""
        if n < 0 or start < 0:
            raise ValueError("samples: n and start must be >= 0")
        out = np.empty((n, 6))
        k = start
        while k < start + n:
            b, i = divmod(k, BLOCK)
            blk = self._blocks.get(b)
            if blk is None:
                blk = self._make_block(b)
            take = min(BLOCK - i, start + n - k)
            out[k - start:k - start + take] = blk[i:i + take]
            k += take
        return out

    def noise(self, t_s: float) -> np.ndarray:
        """Noise at time ``t_s`` [s] (linear interpolation between samples): (6,) position, velocity.

        Zero when disabled.
        """
        t = float(t_s)
        if not math.isfinite(t) or t < 0.0:
            raise ValueError(f"t_s: expected a finite time >= 0 [s], got {t_s!r}")
        if not self.enabled:
            return np.zeros(6)
        kf = t * self.sample_rate_hz
        k0 = int(kf + 1e-9)
        frac = kf - k0
        y0 = self._sample(k0)
        if frac <= 1e-9:
            return y0.copy()
        return y0 + frac * (self._sample(k0 + 1) - y0)

    def noise_rows(self, times_s) -> np.ndarray:
        """:meth:`noise` at many times as one ``(N, 6)`` array, with its arithmetic (same sample
        index, same interpolation), so each row equals ``noise(times_s[i])`` bit for bit
        (tests/unit/sim_bridge/test_fast_loop.py). Zeros when disabled.
        """
        t = np.ascontiguousarray(times_s, dtype=float).ravel()
        if not np.all(np.isfinite(t)) or np.any(t < 0.0):
            raise ValueError("times_s: expected finite times >= 0 [s]")
        if not self.enabled or t.size == 0:
            return np.zeros((t.size, 6))
        kf = t * self.sample_rate_hz
        k0 = (kf + 1e-9).astype(np.int64)              # int() of noise(): truncation, t >= 0
        frac = kf - k0
        first = int(k0.min())
        table = self.samples(int(k0.max()) + 2 - first, start=first)
        y0 = table[k0 - first]
        y1 = table[k0 + 1 - first]
        out = y0 + frac[:, None] * (y1 - y0)
        exact = frac <= 1e-9
        out[exact] = y0[exact]
        return out

    def measure(self, t_s: float, state: Any) -> Measurement:
        """The controller's ``Measurement`` at time ``t_s``.

        Parameters
        ----------
        t_s : float
            Time [s] indexing the noise sequence.
        state : PlantState or mapping
            Supplies ``quad_position``, ``quad_velocity``, ``quad_quaternion``,
            ``quad_body_rate``, ``payload_position``, ``payload_velocity``.

        Returns
        -------
        dict
            Quadrotor fields exact (the state's own arrays, not copied: a
            :class:`~sim_bridge.plant.dynamics.PlantState` holds read-only snapshots);
            ``payload_position`` [m] and ``payload_velocity`` [m/s] new arrays
            with the filtered noise added.
        """
        pos = np.asarray(_get(state, "payload_position"), dtype=float)
        vel = np.asarray(_get(state, "payload_velocity"), dtype=float)
        if self.enabled:
            n = self.noise(t_s)
            pos = pos + n[:3]
            vel = vel + n[3:]
        else:
            self.noise(t_s)          # validates t_s
            pos, vel = pos.copy(), vel.copy()
        return Measurement(
            quad_position=np.asarray(_get(state, "quad_position"), dtype=float),
            quad_velocity=np.asarray(_get(state, "quad_velocity"), dtype=float),
            quad_quaternion=np.asarray(_get(state, "quad_quaternion"), dtype=float),
            quad_body_rate=np.asarray(_get(state, "quad_body_rate"), dtype=float),
            payload_position=pos,
            payload_velocity=vel,
        )
