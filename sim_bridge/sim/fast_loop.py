"""The ``simulate`` loop compiled: many controller ticks of sec. 3.4 in one numba call.

``sim_bridge.sim.scenario.simulate`` runs, per controller tick ``t_k = k / rate``: the noisy
measurement (sec. 3.4.3, ``sensors.PayloadMeasurementNoise``), the scheduler's reference
(Algorithm 4, ``companion.schedule``), Controller A/B/C (Fig. 3.2), the history rows, and the
plant's RK4 steps to ``t_{k+1}`` with the command held. In Python that is ~40 calls per tick.
:func:`run` does the same ticks in blocks, each block one call of :func:`_run_ticks`:

* the noise of the block's ticks comes from ``PayloadMeasurementNoise.noise_rows`` (its own
  arithmetic, batched);
* the references from ``ShapedTrajectory.sample_rows`` (the scalar ``sample``'s arithmetic,
  batched); a block ends at each tick where a maneuver comes due, where the scheduler itself
  plans it from the measured state (Algorithm 4), so its replanning is unchanged;
* Controller A/B/C is ``kernel_c.controller_step`` (the compiled stages of
  ``KernelGeometricController``), an invalid tick holds the last command as the Python path does;
* the plant is advanced by its own ``rk4_advance`` (``Plant.compiled_arrays``), recorded by
  ``history.fill_plant_row`` (``HistoryRecorder``'s layout) into the recorder's block.

Every number equals the Python loop's (tests/unit/sim_bridge/test_fast_loop.py compares whole histories of
Sims 1-6 with Controllers A, B, C bit for bit). The loop applies when the scenario measures
the payload directly, the controller is a single-rate ``KernelGeometricController`` without
hold compensation, shaping is not adaptive and the plant is in its fixed-step mode without a
pending impulse (:func:`eligible`); anything else takes the Python loop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.control import kernel_c as K
from sim_bridge.sim.history import fill_plant_row
from sim_bridge.plant.dynamics import QQ, RP, RQ, VP, VQ, WQ, rk4_advance

_cache_checked = False


def drop_stale_cache() -> None:
    """numba's on-disk cache of a function is keyed on its own file only: drop this module's and
    ``history.fill_plant_row``'s cached machine code when a module they compile in (kernel_c, the
    controller stages, plant, history) is newer, so an edited stage is never run from stale code.
    Called by :func:`run` before its first compiled call in a process (not at import)."""
    import glob
    import os

    import companion.control.attitude as a
    import companion.control.flatness as f
    import companion.control.oscillation as o
    import companion.control.swing_prediction as sp
    import companion.frames as fr
    import sim_bridge.sim.history as h
    import sim_bridge.plant.dynamics as p

    newest = max(os.path.getmtime(m.__file__) for m in (K, a, f, o, sp, fr, h, p))
    newest = max(newest, os.path.getmtime(__file__))
    for mod in ("fast_loop", "history"):
        for path in glob.glob(os.path.join(os.path.dirname(__file__), "__pycache__", f"{mod}.*.nb[ic]")):
            try:
                if os.path.getmtime(path) < newest:
                    os.remove(path)
            except OSError:
                pass                         # another process removed or rewrote it

#: ticks per compiled block (bounds the block's noise, reference and row arrays)
BLOCK_TICKS = 2000

# extras columns filled inside the loop (indices passed in ``ecol``)
E_REF_P, E_REF_V, E_SWING, E_MAN, E_CTL = 0, 1, 2, 3, 4


@njit(cache=True)
def _run_ticks(k0, k1, n_ticks, tick_rate, sub, rec_every, dt_sub, x, pp, u, work, h_max, time_s,
               noise, noise_on, refs, man, cp, cst, co, ecol, n_cables, diag, prow, erow, ex_row, io):
    """Ticks ``k0 .. k1 - 1`` of ``simulate``'s loop; rows into ``prow`` / ``erow`` from 0.

    ``io`` in/out: [0] rows written, [1] next tick, [2] plant status (0 ok), [3] last output held,
    [4] a valid output exists (else ``co`` holds the hover command). ``time_s[0]``: plant time.
    """
    n_rec = 0
    mp = np.empty(3)
    mv = np.empty(3)
    c_rp, c_rv, c_sw, c_man, c_ctl = ecol[0], ecol[1], ecol[2], ecol[3], ecol[4]
    for k in range(k0, k1):
        t = k / tick_rate
        i = k - k0
        for a in range(3):
            if noise_on:
                mp[a] = x[RP + a] + noise[i, a]
                mv[a] = x[VP + a] + noise[i, 3 + a]
            else:
                mp[a] = x[RP + a]
                mv[a] = x[VP + a]
        st = K.controller_step(t, x[RQ:RQ + 3], x[VQ:VQ + 3], x[QQ:QQ + 4], x[WQ:WQ + 3], mp, mv,
                               refs[i, 0:3], refs[i, 3:6], refs[i, 6:9], refs[i, 9:12], refs[i, 12:15],
                               0.0, 0.0, 0.0, man[i], cp, cst, co)
        held = st != 0                              # co keeps the last valid (or hover) command
        io[3] = 1 if held else 0
        if not held:
            io[4] = 1
        record = k % rec_every == 0 or k == n_ticks
        if record:
            for a in range(3):
                ex_row[c_rp + a] = refs[i, a]
                ex_row[c_rv + a] = refs[i, 3 + a]
            ex_row[c_sw] = co[K.O_ANG]
            ex_row[c_man] = 1.0 if man[i] else 0.0
            # history_schema.control_values: rpm, thrust, moment, f_des, f_oscil, f_path, payload ref, sat, held
            for a in range(4):
                ex_row[c_ctl + a] = co[K.O_RPM + a]
            ex_row[c_ctl + 4] = co[K.O_F]
            for a in range(3):
                ex_row[c_ctl + 5 + a] = co[K.O_M + a]
                ex_row[c_ctl + 8 + a] = co[K.O_FDES + a]
                ex_row[c_ctl + 11 + a] = co[K.O_FOSC + a]
                ex_row[c_ctl + 14 + a] = co[K.O_FPATH + a]
                ex_row[c_ctl + 17 + a] = co[K.O_RDP + a]
            ex_row[c_ctl + 20] = co[K.O_SAT]
            ex_row[c_ctl + 21] = 1.0 if held else 0.0
            fill_plant_row(t, x, pp, u, n_cables, diag, prow[n_rec])
            erow[n_rec, :] = ex_row
            n_rec += 1
        if k == n_ticks:
            io[1] = k + 1
            break
        rpm = co[K.O_RPM:K.O_RPM + 4]
        for j in range(sub):
            status = rk4_advance(x, pp, rpm, u, time_s[0], dt_sub, h_max, work)
            if status != 0:
                io[0], io[1], io[2] = n_rec, k, status
                return
            time_s[0] += dt_sub
            if record and j + 1 < sub:
                fill_plant_row(t + (j + 1) * dt_sub, x, pp, u, n_cables, diag, prow[n_rec])
                erow[n_rec, :] = ex_row
                n_rec += 1
        io[1] = k + 1
    io[0] = n_rec
    io[2] = 0


def eligible(scenario, ctrl, plant, adaptive, outer_every: int) -> bool:
    """True when :func:`run` reproduces the Python loop for this run (module docstring)."""
    return (scenario.payload_source == "direct" and isinstance(ctrl, K.KernelGeometricController)
            and ctrl.compiled and adaptive is None and outer_every == 1 and plant.compiled_arrays() is not None)


def _hold_rows(position, n: int) -> np.ndarray:
    rows = np.zeros((n, 15))
    rows[:, 0:3] = position
    return rows


@dataclass(frozen=True)
class _Kernel:
    """What :func:`_run_ticks` works on: the plant's and controller's compiled arrays, the extras columns it
    fills (``ecol``, plus ``c_xy`` filled here) and the block's row buffers."""

    x: np.ndarray
    pp: np.ndarray
    u: np.ndarray
    work: np.ndarray
    h_max: float
    n_cables: int
    ecol: np.ndarray            # E_REF_P, E_REF_V, E_SWING, E_MAN, E_CTL columns of the extras
    c_xy: int                   # the extras' xy_error_m column
    co: np.ndarray              # the controller's output (kernel_c's O_* layout)
    cp: np.ndarray
    cst: np.ndarray
    time_s: np.ndarray          # [0]: the plant's time
    io: np.ndarray              # _run_ticks' in/out flags
    diag: np.ndarray
    ex_row: np.ndarray
    prow: np.ndarray            # plant rows of one block
    erow: np.ndarray            # extras rows of one block


def _kernel(plant, ctrl, rec, cols, n_ticks: int, rec_every: int, sub: int) -> _Kernel:
    """The arrays of one compiled run: the plant's state, the controller's hover command, empty row buffers."""
    from companion import history_schema as hs

    x, pp, u, work, h_max = plant.compiled_arrays()
    n_cables = plant.n_cables
    ecol = np.array([hs.span(cols, "ref_x_m", 3).start, hs.span(cols, "ref_vx_m_s", 3).start,
                     cols.index("ref_swing_angle_deg"), cols.index("maneuvering"),
                     hs.span(cols, hs.CONTROL_COLUMNS[0], len(hs.CONTROL_COLUMNS)).start], dtype=np.int64)
    co = np.empty(K.NO)
    _load_output(co, ctrl.hover_output())
    cp, cst = ctrl.kernel_arrays()
    rows_cap = (min(BLOCK_TICKS, n_ticks + 1) // rec_every + 2) * sub
    return _Kernel(x=x, pp=pp, u=u, work=work, h_max=h_max, n_cables=n_cables, ecol=ecol,
                   c_xy=cols.index("xy_error_m"), co=co, cp=cp, cst=cst,
                   time_s=np.array([float(plant.time_s)]), io=np.zeros(5, dtype=np.int64),
                   diag=np.zeros(5 + 2 * n_cables), ex_row=np.full(len(cols), np.nan),
                   prow=np.empty((rows_cap, rec.n_plant_columns or _plant_width(plant))),  # rows are written whole
                   erow=np.empty((rows_cap, len(cols))))


class _Segments:
    """The reference in force, block by block: the hold of the start, or the maneuver the scheduler planned
    (Algorithm 4) at the tick it came due, from the measured state."""

    def __init__(self, scheduler, r0):
        self.scheduler, self.r0 = scheduler, r0
        self.seg = None                                   # (trajectory, maneuver) in force, None: hold
        if scheduler is not None:
            self.starts = np.sort(np.array([m.start_s for m in scheduler.schedule.maneuvers], dtype=float))
            self.maneuvers = scheduler.schedule.maneuvers

    def cut(self, k: int, ks: np.ndarray, ts: np.ndarray, x: np.ndarray):
        """``(k_end, ks, ts)`` of the block from tick ``k``: planned at its first tick when a maneuver is
        due there, ending where the next maneuver comes due."""
        sched = self.scheduler
        k_end = k + len(ks)
        if sched is None:
            return k_end, ks, ts
        due = np.searchsorted(self.starts, ts, side="right")
        if due[0] > sched.maneuvers_planned:
            out = sched.reference(float(ts[0]), x[RQ:RQ + 3].copy(), x[VQ:VQ + 3].copy())
            self.seg = (out.trajectory, self.maneuvers[out.maneuver_index - 1])
        later = np.nonzero(due > due[0])[0]
        if later.size:                      # the block ends where the next maneuver comes due
            k_end = k + int(later[0])
            ks, ts = ks[:later[0]], ts[:later[0]]
        return k_end, ks, ts

    def rows(self, ts: np.ndarray):
        """``(refs, maneuvering)`` of the block's ticks: (n, 15) reference rows and (n,) flags."""
        if self.seg is None:
            start = self.scheduler.start_position if self.scheduler is not None else self.r0
            return _hold_rows(start, len(ts)), np.zeros(len(ts), dtype=np.bool_)
        traj, m = self.seg
        t_eval = ts - m.start_s
        refs = traj.sample_rows(t_eval)
        man = ((0.0 <= t_eval) & (t_eval <= m.duration_s)) | any(c != 0.0 for c in m.acceleration_m_s2)
        return refs, man


class _Progress:
    """``progress(fraction)`` about every 5 %, never twice for the same fraction."""

    def __init__(self, progress, n_ticks: int):
        self.progress, self.n_ticks = progress, n_ticks
        self.next, self.reported = 0.05, 0.0

    def after(self, k: int) -> None:
        if self.progress is None:
            return
        done = min(k, self.n_ticks) / self.n_ticks
        if done > self.reported and (done >= self.next or k > self.n_ticks):
            self.progress(done)
            self.reported = done
            while self.next <= done:
                self.next += 0.05


def _take_rows(kn: _Kernel, n: int, plant, rec, extras, n_rec: int) -> None:
    """The block's ``n`` rows into the recorder and ``extras[n_rec:]``; the xy error with Python's
    ``math.hypot`` (the Python loop's function), from the rows' positions."""
    prow, erow = kn.prow, kn.erow
    qx, qy = prow[:n, 1], prow[:n, 2]
    rx, ry = erow[:n, kn.ecol[0]], erow[:n, kn.ecol[0] + 1]
    erow[:n, kn.c_xy] = list(map(math.hypot, (qx - rx).tolist(), (qy - ry).tolist()))
    rec.record_rows(plant, prow[:n])
    extras[n_rec:n_rec + n] = erow[:n]


def run(*, plant, ctrl, sensor, scheduler, r0, rec, extras, cols, n_ticks: int, tick_rate: float, sub: int,
        rec_every: int, dt_sub: float, progress=None):
    """``simulate``'s loop (its variables by name); returns ``(n_rec, error)`` like the Python loop."""
    global _cache_checked
    if not _cache_checked:
        drop_stale_cache()
        _cache_checked = True
    kn = _kernel(plant, ctrl, rec, cols, n_ticks, rec_every, sub)
    segments = _Segments(scheduler, r0)
    report = _Progress(progress, n_ticks)
    n_rec = 0
    error = None
    k = 0
    block = BLOCK_TICKS if progress is None else max(1, min(BLOCK_TICKS, math.ceil(n_ticks / 20)))
    while k <= n_ticks:
        ks = np.arange(k, min(n_ticks + 1, k + block))
        k_end, ks, ts = segments.cut(k, ks, ks / tick_rate, kn.x)
        refs, man = segments.rows(ts)
        noise = sensor.noise_rows(ts)
        _run_ticks(k, k_end, n_ticks, float(tick_rate), sub, rec_every, dt_sub, kn.x, kn.pp, kn.u, kn.work,
                   kn.h_max, kn.time_s, noise, sensor.enabled, np.ascontiguousarray(refs), man, kn.cp, kn.cst,
                   kn.co, kn.ecol, kn.n_cables, kn.diag, kn.prow, kn.erow, kn.ex_row, kn.io)
        n = int(kn.io[0])
        _take_rows(kn, n, plant, rec, extras, n_rec)
        n_rec += n
        if kn.io[2] != 0:
            plant.end_compiled_segment(kn.time_s[0], kn.co[K.O_RPM:K.O_RPM + 4])
            try:
                plant.raise_step_status(int(kn.io[2]), dt_sub)
            except (RuntimeError, ValueError) as exc:
                error = f"plant diverged at t = {plant.time_s:.3f} s: {exc}"
            break
        k = int(kn.io[1])
        report.after(k)
    else:
        plant.end_compiled_segment(kn.time_s[0], kn.co[K.O_RPM:K.O_RPM + 4])
    if kn.io[4]:
        ctrl.adopt_kernel_output(kn.co, held=bool(kn.io[3]))
    return n_rec, error


def _plant_width(plant) -> int:
    from companion.history_schema import plant_columns
    return len(plant_columns(plant.n_cables))


def _load_output(o: np.ndarray, out) -> None:
    """A ``ControlOutput`` into the kernel's ``O_*`` layout (the hover command before a valid tick)."""
    d = out.diagnostics
    o[:] = 0.0
    o[K.O_RPM:K.O_RPM + 4] = out.rpm
    o[K.O_F] = out.thrust_N
    o[K.O_M:K.O_M + 3] = out.moment_Nm
    o[K.O_MT:K.O_MT + 4] = out.motor_thrust_N
    o[K.O_FDES:K.O_FDES + 3] = d["f_des_N"]
    o[K.O_FOSC:K.O_FOSC + 3] = d["f_oscil_N"]
    o[K.O_FPATH:K.O_FPATH + 3] = d["f_path_N"]
    o[K.O_Q:K.O_Q + 4] = out.q_des
    o[K.O_WFF:K.O_WFF + 3] = out.body_rate_des_rad_s
    o[K.O_RDP:K.O_RDP + 3] = out.payload_ref_position
    o[K.O_VDP:K.O_VDP + 3] = out.payload_ref_velocity
    o[K.O_ANG] = d["ref_swing_angle_deg"]
    o[K.O_SAT] = 1.0 if out.saturated else 0.0
