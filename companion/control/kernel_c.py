"""Compiled Controllers A, B and C: one numba call per control step (Fig. 3.2, stages 1-6).

:class:`KernelGeometricController` is a :class:`~companion.control.geometric.GeometricController`
whose single-rate ``update`` runs all six stages of Fig. 3.2 in one compiled function,
:func:`controller_step`, instead of some 40 Python calls. Its outputs equal the Python path's
(``tests/unit/companion/test_control_kernel_c.py`` replays closed-loop runs of Controllers A, B, C through both
and compares every output, tick by tick). Multi-rate use (``attitude_rate_hz``) and the hold
compensation stage (``companion.control.hold_compensation``) take the Python path; invalid inputs
hold the last command as there.

The stateless stages are the project's own scalar functions, compiled here as they are (their
code objects with their helpers rebound to compiled versions), so their equations exist once:

* eq. (3.2) ``companion.frames.quat_to_rows``;
* eqs. (3.21)-(3.27) ``companion.control.oscillation.oscillation_force_scalar`` / ``unit_and_rate``;
* eqs. (3.39)-(3.41) ``companion.control.attitude.desired_attitude_scalar``;
* Appendix A ``companion.control.flatness.flat_state``.

The stateful stages keep their state in one float array instead of objects, written out in the
same operation order as their Python classes (so the same IEEE results):

* swing prediction, eqs. (3.28)-(3.33) (``SwingPredictor``: exact first-order-hold step of (3.30),
  constraints (3.31)-(3.32), at-rest reference (3.33));
* position PID, eqs. (3.34)-(3.37) (``PositionPID.update_scalar``) and thrust (3.38);
* attitude PID, eqs. (3.42)-(3.45) (``AttitudePID.update_rows``, cited form of (3.43));
* allocation and saturation, eq. (3.48), sec. 3.3.4 (``Allocator.allocate``).
"""
from __future__ import annotations

import math
import types

import numpy as np
from numba import njit

from companion.control import attitude as _attitude
from companion.control import flatness as _flatness
from companion.control import oscillation as _oscillation
from companion.control import swing_prediction as _swing
from companion.control.geometric import GeometricController
from companion.control.interface import ControlOutput, Measurement, Reference
from companion import frames as _frames


def _compiled(fn, **helpers):
    """``fn`` compiled by numba with global helpers replaced by compiled ones (same code object)."""
    g = dict(fn.__globals__)
    g.update(helpers)
    f = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
    return njit(cache=True)(f)


_quat_to_rows = _compiled(_frames.quat_to_rows)
_unit_and_rate = _compiled(_oscillation.unit_and_rate)
_oscillation_force = _compiled(_oscillation.oscillation_force_scalar, unit_and_rate=_unit_and_rate)
_desired_attitude = _compiled(_attitude.desired_attitude_scalar, quat_to_rows=_quat_to_rows)
_advance = _compiled(_swing.advance_offset)       # eq. (3.30), the predictor's own step
_flat_state = _compiled(_flatness.flat_state, _cross=_compiled(_flatness._cross), _dot=_compiled(_flatness._dot))

# -- layout of the parameter array ---------------------------------------------------------------
P_L, P_W, P_W2 = 0, 1, 2                  # swing prediction: l, 2 pi / T_d, its square
P_OKP, P_OKD = 3, 6                       # K_p^oscil, K_d^oscil diagonals
P_KP, P_KD, P_KI = 9, 12, 15              # K_p, K_d, K_i^path
P_KPATH, P_KOSC, P_M, P_G = 18, 19, 20, 21
P_KR, P_KW, P_KIA, P_C2, P_J = 22, 25, 28, 31, 34
P_KT, P_KQ, P_A, P_W2MIN, P_W2MAX = 37, 38, 39, 40, 41
P_USE_OSC, P_USE_PRED, P_DTN, P_ATT_RATE = 42, 43, 44, 45
P_HALF = 46       # 0.5 at run time: ``c ** p[P_HALF]`` calls libm pow as Python's ``c ** 0.5`` does
NP = 47           # (a literal 0.5 lets LLVM emit sqrt, which differs from pow in the last bit)
# -- layout of the state array ---------------------------------------------------------------------
S_ACTIVE, S_EX, S_EY, S_VX, S_VY, S_AXP, S_AYP, S_TP, S_HAS_TP = 0, 1, 2, 3, 4, 5, 6, 7, 8
S_EINT, S_EI = 9, 12                       # position and attitude integrals
S_TPREV, S_HAS_TPREV, S_TOUTER, S_HAS_TOUTER = 15, 16, 17, 18
NS = 19
# -- layout of the output array ----------------------------------------------------------------------
O_RPM, O_F, O_M, O_MT, O_FDES, O_FOSC, O_FPATH, O_Q, O_WFF, O_RDP, O_VDP, O_ANG, O_SAT, O_TDES = (
    0, 4, 5, 8, 12, 15, 18, 21, 25, 28, 31, 34, 35, 36)      # O_TDES: F^thrust of (3.38) before saturation
NO = 37

HOLD = 1


@njit(cache=True)
def _finite3(a):
    return math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])


@njit(cache=True)
def controller_step(t, r, v, q, w, rp, vp, rd, vd, ad, jd, sd, yaw, yaw_rate, yaw_acc, maneuvering,
                    p, st, out):
    """One single-rate step of Controller A/B/C into ``out``; 0, or ``HOLD`` (invalid: caller holds).

    ``p``: parameters (``P_*`` layout), ``st``: state (``S_*``, updated in place as the Python
    stages update theirs, also on a step that ends in a hold), ``out``: ``O_*`` layout.
    """
    if not (_finite3(r) and _finite3(v) and _finite3(w) and _finite3(rd) and _finite3(vd) and _finite3(ad)
            and _finite3(jd) and _finite3(sd)):
        return HOLD
    for i in range(4):
        if not math.isfinite(q[i]):
            return HOLD
    if not (math.isfinite(t) and math.isfinite(yaw) and math.isfinite(yaw_rate) and math.isfinite(yaw_acc)):
        return HOLD
    qn = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not qn > 0.5:
        return HOLD
    R = _quat_to_rows(q[0] / qn, q[1] / qn, q[2] / qn, q[3] / qn)
    use_osc = p[P_USE_OSC] > 0.5
    if use_osc:
        for i in range(3):
            if not (math.isfinite(rp[i]) and math.isfinite(vp[i])):
                return HOLD
    dtn = p[P_DTN]
    if st[S_HAS_TOUTER] > 0.5:
        dt = min(max(t - st[S_TOUTER], 0.0), 5.0 * dtn)
    else:
        dt = dtn

    # 1. swing prediction (3.28)-(3.33)
    lp = p[P_L]
    if p[P_USE_PRED] > 0.5 and maneuvering:
        ax, ay = ad[0], ad[1]
        if not (st[S_ACTIVE] > 0.5) or not (st[S_HAS_TP] > 0.5):
            st[S_ACTIVE] = 1.0
            st[S_EX] = st[S_EY] = st[S_VX] = st[S_VY] = 0.0
            st[S_AXP], st[S_AYP], st[S_TP], st[S_HAS_TP] = ax, ay, t, 1.0
        else:
            h = t - st[S_TP]
            if h > 0.0:
                st[S_EX], st[S_VX] = _advance(p[P_W], p[P_W2], h, st[S_AXP], ax, st[S_EX], st[S_VX])
                st[S_EY], st[S_VY] = _advance(p[P_W], p[P_W2], h, st[S_AYP], ay, st[S_EY], st[S_VY])
                st[S_AXP], st[S_AYP], st[S_TP] = ax, ay, t
        ex, ey, pvx, pvy = st[S_EX], st[S_EY], st[S_VX], st[S_VY]
        rho2 = (ex * ex + ey * ey) / (lp * lp)
        if rho2 > 0.9999:                      # prediction beyond 89 deg: clamp the offset
            k = math.sqrt(0.9999 / rho2)
            ex, ey, rho2 = ex * k, ey * k, 0.9999
        ez = lp * math.sqrt(1.0 - rho2)          # (3.31)
        vz = -(ex * pvx + ey * pvy) / ez        # (3.32)
        rdp = (rd[0] + ex, rd[1] + ey, rd[2] + ez)
        vdp = (vd[0] + pvx, vd[1] + pvy, vd[2] + vz)
        rho = math.sqrt(st[S_EX] * st[S_EX] + st[S_EY] * st[S_EY]) / lp
        ref_angle = math.degrees(math.asin(min(1.0, rho)))
    else:
        if p[P_USE_PRED] > 0.5:
            st[S_ACTIVE] = 0.0                  # not maneuvering: (3.33), the next maneuver restarts
        rdp = (rd[0], rd[1], rd[2] + lp)         # (3.33)
        vdp = (vd[0], vd[1], vd[2])
        ref_angle = 0.0

    # 2. oscillation controller (3.21)-(3.27)
    if use_osc:
        c = (rp[0] - r[0], rp[1] - r[1], rp[2] - r[2])
        cdot = (vp[0] - v[0], vp[1] - v[1], vp[2] - v[2])
        cd = (rdp[0] - rd[0], rdp[1] - rd[1], rdp[2] - rd[2])
        cddot = (vdp[0] - vd[0], vdp[1] - vd[1], vdp[2] - vd[2])
        n1 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        n2 = cd[0] * cd[0] + cd[1] * cd[1] + cd[2] * cd[2]
        if math.sqrt(n1) < 1e-9 or math.sqrt(n2) < 1e-9:   # unit_and_rate's zero-length refusal
            return HOLD
        fosc = _oscillation_force(c, cdot, cd, cddot, (p[P_OKP], p[P_OKP + 1], p[P_OKP + 2]),
                                  (p[P_OKD], p[P_OKD + 1], p[P_OKD + 2]))
    else:
        fosc = (0.0, 0.0, 0.0)

    # 3. position controller (3.34)-(3.37)
    fp0 = fp1 = fp2 = 0.0
    for k in range(3):
        ep = rd[k] - r[k]
        st[S_EINT + k] += dt * ep
        f = p[P_KP + k] * ep + p[P_KD + k] * (vd[k] - v[k]) + p[P_KI + k] * st[S_EINT + k]
        if k == 0:
            fp0 = f
        elif k == 1:
            fp1 = f
        else:
            fp2 = f
    m, kpa, kos = p[P_M], p[P_KPATH], p[P_KOSC]
    fd0 = kpa * fp0 + kos * fosc[0] + m * ad[0]
    fd1 = kpa * fp1 + kos * fosc[1] + m * ad[1]
    fd2 = kpa * fp2 + kos * fosc[2] - m * p[P_G] + m * ad[2]
    if not (math.isfinite(fd0) and math.isfinite(fd1) and math.isfinite(fd2)):
        return HOLD

    # 4. flatness feedforward (Appendix A); undefined (free fall, 90 deg pitch) -> none
    _, wff, wdff = _flat_rates(ad, jd, sd, yaw, yaw_rate, yaw_acc, p[P_G])
    st[S_TOUTER], st[S_HAS_TOUTER] = t, 1.0
    thrust = -(fd0 * R[0][2] + fd1 * R[1][2] + fd2 * R[2][2])   # (3.38)

    # 4. desired attitude (3.39)-(3.41)
    qdes, Rd = _desired_attitude(fd0, fd1, fd2, yaw)

    # 5. attitude PID (3.42)-(3.45)
    if st[S_HAS_TPREV] > 0.5:
        dta = min(max(t - st[S_TPREV], 0.0), 5.0 * dtn)
    else:
        dta = 1.0 / p[P_ATT_RATE]
    M00 = Rd[0][0] * R[0][0] + Rd[1][0] * R[1][0] + Rd[2][0] * R[2][0]
    M01 = Rd[0][0] * R[0][1] + Rd[1][0] * R[1][1] + Rd[2][0] * R[2][1]
    M02 = Rd[0][0] * R[0][2] + Rd[1][0] * R[1][2] + Rd[2][0] * R[2][2]
    M10 = Rd[0][1] * R[0][0] + Rd[1][1] * R[1][0] + Rd[2][1] * R[2][0]
    M11 = Rd[0][1] * R[0][1] + Rd[1][1] * R[1][1] + Rd[2][1] * R[2][1]
    M12 = Rd[0][1] * R[0][2] + Rd[1][1] * R[1][2] + Rd[2][1] * R[2][2]
    M20 = Rd[0][2] * R[0][0] + Rd[1][2] * R[1][0] + Rd[2][2] * R[2][0]
    M21 = Rd[0][2] * R[0][1] + Rd[1][2] * R[1][1] + Rd[2][2] * R[2][1]
    M22 = Rd[0][2] * R[0][2] + Rd[1][2] * R[1][2] + Rd[2][2] * R[2][2]
    er = (0.5 * (M21 - M12), 0.5 * (M02 - M20), 0.5 * (M10 - M01))
    wd = (M00 * wff[0] + M10 * wff[1] + M20 * wff[2],
          M01 * wff[0] + M11 * wff[1] + M21 * wff[2],
          M02 * wff[0] + M12 * wff[1] + M22 * wff[2])
    wdd = (M00 * wdff[0] + M10 * wdff[1] + M20 * wdff[2],
           M01 * wdff[0] + M11 * wdff[1] + M21 * wdff[2],
           M02 * wdff[0] + M12 * wdff[1] + M22 * wdff[2])
    ew = (w[0] - wd[0], w[1] - wd[1], w[2] - wd[2])          # (3.44)
    for k in range(3):                                       # (3.45), rectangle rule
        st[S_EI + k] += dta * (ew[k] + p[P_C2 + k] * er[k])
    J0, J1, J2 = p[P_J], p[P_J + 1], p[P_J + 2]
    jw = (J0 * wd[0], J1 * wd[1], J2 * wd[2])
    gyro = (wd[1] * jw[2] - wd[2] * jw[1], wd[2] * jw[0] - wd[0] * jw[2], wd[0] * jw[1] - wd[1] * jw[0])
    Js = (J0, J1, J2)
    mm = [0.0, 0.0, 0.0]
    for k in range(3):                                       # (3.42)
        mm[k] = (-p[P_KR + k] * er[k] - p[P_KW + k] * ew[k] - p[P_KIA + k] * st[S_EI + k]
                 + Js[k] * wdd[k] + gyro[k])

    # 6. allocation and saturation (3.48), sec. 3.3.4
    kt, kq, a = p[P_KT], p[P_KQ], p[P_A]
    lo, hi = p[P_W2MIN], p[P_W2MAX]
    tt = thrust / kt
    x = mm[0] / (kt * a)
    y = mm[1] / (kt * a)
    z = mm[2] / kq
    wsq = (0.25 * (tt - x + y + z), 0.25 * (tt + x - y + z), 0.25 * (tt + x + y - z), 0.25 * (tt - x - y - z))
    sat = False
    cc = [0.0, 0.0, 0.0, 0.0]
    for i in range(4):
        vv = wsq[i]
        if not vv >= lo:
            vv = lo
            sat = True
        elif vv > hi:
            vv = hi
            sat = True
        cc[i] = vv
    f_ach = kt * (cc[0] + cc[1] + cc[2] + cc[3])
    m0 = kt * a * (-cc[0] + cc[1] + cc[2] - cc[3])
    m1 = kt * a * (cc[0] - cc[1] + cc[2] - cc[3])
    m2 = kq * (cc[0] + cc[1] - cc[2] - cc[3])
    if not (math.isfinite(f_ach) and math.isfinite(m0) and math.isfinite(m1) and math.isfinite(m2)):
        return HOLD
    st[S_TPREV], st[S_HAS_TPREV] = t, 1.0
    for i in range(4):
        rpm = cc[i] ** p[P_HALF]              # Allocator.allocate: c ** 0.5 (libm pow, see P_HALF)
        out[O_RPM + i] = rpm
        out[O_MT + i] = kt * rpm ** 2
    out[O_F] = f_ach
    out[O_TDES] = thrust
    out[O_M], out[O_M + 1], out[O_M + 2] = m0, m1, m2
    out[O_FDES], out[O_FDES + 1], out[O_FDES + 2] = fd0, fd1, fd2
    out[O_FOSC], out[O_FOSC + 1], out[O_FOSC + 2] = kos * fosc[0], kos * fosc[1], kos * fosc[2]
    out[O_FPATH], out[O_FPATH + 1], out[O_FPATH + 2] = kpa * fp0, kpa * fp1, kpa * fp2
    for i in range(4):
        out[O_Q + i] = qdes[i]
    for i in range(3):
        out[O_WFF + i] = wff[i]
        out[O_RDP + i] = rdp[i]
        out[O_VDP + i] = vdp[i]
    out[O_ANG] = ref_angle
    out[O_SAT] = 1.0 if sat else 0.0
    return 0


@njit(cache=True)
def _flat_rates(ad, jd, sd, yaw, yaw_rate, yaw_acc, g):
    """Appendix A body rate and acceleration, or zeros where ``flat_state`` refuses (as the Python path)."""
    tx, ty, tz = ad[0], ad[1], ad[2] - g
    if math.sqrt(tx * tx + ty * ty + tz * tz) < 1e-9:
        return False, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    z = (-tx / n, -ty / n, -tz / n)
    cy, sy_ = math.cos(yaw), math.sin(yaw)
    wx = z[1] * 0.0 - z[2] * sy_
    wy = z[2] * cy - z[0] * 0.0
    wz = z[0] * sy_ - z[1] * cy
    if math.sqrt(wx * wx + wy * wy + wz * wz) < 1e-9:
        return False, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    _, _, _, om, omd = _flat_state(ad[0], ad[1], ad[2], jd[0], jd[1], jd[2], sd[0], sd[1], sd[2],
                                   yaw, yaw_rate, yaw_acc, g)
    return True, om, omd


_WARM = []


def _warm(p) -> None:
    """Load (or compile) :func:`controller_step` once per process, on scratch state, so the first
    control tick of a flight does not wait for it (~1 s on a busy machine)."""
    if _WARM:
        return
    z3, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    controller_step(0.0, z3, z3, q, z3, np.array([0.0, 0.0, 1.0]), z3, z3, z3, z3, z3, z3, 0.0, 0.0, 0.0, True,
                    p.copy(), np.zeros(NS), np.empty(NO))
    _WARM.append(True)


class KernelGeometricController(GeometricController):
    """Controller A, B or C with the single-rate step compiled (module docstring); same arguments.

    The contract of ``companion.control.interface``: a :class:`Reference` in, a
    :class:`ControlOutput` out (packed by ``GeometricController._pack``, as the Python path).
    Multi-rate use, the hold compensation stage (``companion.control.hold_compensation``) and a
    reference that is not a :class:`Reference` take the Python path.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        pos, att, al = self.position, self.attitude, self.allocator
        p = np.zeros(NP)
        p[P_OKP:P_OKP + 3], p[P_OKD:P_OKD + 3] = self._okp, self._okd
        p[P_KP:P_KP + 3], p[P_KD:P_KD + 3], p[P_KI:P_KI + 3] = pos.kp, pos.kd, pos.ki
        p[P_KPATH], p[P_KOSC], p[P_M], p[P_G] = pos.k_path, pos.k_oscil, pos.m, pos.g
        p[P_KR:P_KR + 3], p[P_KW:P_KW + 3], p[P_KIA:P_KIA + 3] = att.kr, att.kw, att.ki
        p[P_C2:P_C2 + 3], p[P_J:P_J + 3] = att.c2, att.J
        p[P_KT], p[P_KQ], p[P_A], p[P_W2MIN], p[P_W2MAX] = al.kt, al.kq, al.a, al.w2_min, al.w2_max
        p[P_USE_OSC] = 1.0 if self.use_oscillation else 0.0
        p[P_USE_PRED] = 1.0 if self.use_prediction else 0.0
        p[P_DTN], p[P_ATT_RATE] = self.dt_nominal, self.attitude_rate_hz
        p[P_HALF] = 0.5
        self._p = p
        self._st = np.zeros(NS)
        self._o = np.empty(NO)
        self._nan3 = np.full(3, np.nan)
        self._load_swing_model()
        _warm(self._p)

    @property
    def compiled(self) -> bool:
        """True when :meth:`update` runs the compiled step (single rate, no hold compensation)."""
        return not self.multirate and self.hold_compensation is None

    def _load_swing_model(self) -> None:
        pr = self.predictor
        self._p[P_L], self._p[P_W], self._p[P_W2] = pr.l, pr.w, pr.w2

    def set_swing_model(self, swing_period_s: float, pendulum_length_m: float) -> None:
        """As ``GeometricController.set_swing_model``: a new T_d and l for (3.28)-(3.33); the prediction
        in progress restarts at the next maneuvering update (as a new ``SwingPredictor`` does)."""
        super().set_swing_model(swing_period_s, pendulum_length_m)
        if hasattr(self, "_st"):
            self._load_swing_model()
            self._st[S_ACTIVE:S_HAS_TP + 1] = 0.0     # a fresh SwingPredictor

    def reset(self, t_s: float = 0.0, measurement=None, reference=None) -> None:
        super().reset(t_s, measurement, reference)
        if hasattr(self, "_st"):
            self._st[:] = 0.0

    def start_from_hover(self, thrust_N: float) -> bool:
        """``GeometricController.start_from_hover`` (eqs. (3.34)-(3.36)), the compiled state as well."""
        ok = super().start_from_hover(thrust_N)
        if ok and hasattr(self, "_st"):
            self._st[S_EINT + 2] = self.position.e_int[2]
        return ok

    def _arrays(self, measurement):
        out = []
        m = Measurement.of(measurement)
        for key, n in (("quad_position", 3), ("quad_velocity", 3), ("quad_quaternion", 4),
                       ("quad_body_rate", 3), ("payload_position", 3), ("payload_velocity", 3)):
            val = getattr(m, key)
            if val is None:
                if key.startswith("payload") and not self.use_oscillation:
                    out.append(self._nan3)
                    continue
                return None
            try:
                a = np.array(val, dtype=np.float64)     # writable, contiguous: the one compiled signature
            except (TypeError, ValueError):
                return None
            if a.shape != (n,):
                return None
            out.append(a)
        return out

    def kernel_arrays(self):
        """``(p, st)``: the live parameter and state arrays of :func:`controller_step`, for a compiled loop
        that runs the step itself (``sim_bridge.sim.fast_loop``); the step advances ``st`` in place."""
        return self._p, self._st

    def adopt_kernel_output(self, o, held: bool = False) -> None:
        """After such a loop: its last :func:`controller_step` output ``o`` becomes this controller's last
        output, as :meth:`update` leaves it (``held``: the last command was a hold, which repeats it)."""
        out = self.output_from_kernel(o)
        self._last = out.as_held() if held else out

    def output_from_kernel(self, o) -> ControlOutput:
        """The :class:`ControlOutput` of a successful :func:`controller_step` (its ``O_*`` array)."""
        rpm = o[O_RPM:O_RPM + 4].tolist()
        return self._pack(rpm, float(o[O_F]), o[O_M:O_M + 3].tolist(), bool(o[O_SAT] > 0.5), float(o[O_TDES]),
                          o[O_FDES:O_FDES + 3].tolist(), o[O_FOSC:O_FOSC + 3].tolist(),
                          o[O_FPATH:O_FPATH + 3].tolist(), o[O_Q:O_Q + 4].tolist(), o[O_WFF:O_WFF + 3].tolist(),
                          o[O_RDP:O_RDP + 3].tolist(), o[O_VDP:O_VDP + 3].tolist(), float(o[O_ANG]), held=False)

    def update(self, t_s: float, measurement, reference: Reference | None) -> ControlOutput:
        """``GeometricController.update`` with stages 1-6 in one compiled call (same outputs)."""
        if not self.compiled or not isinstance(reference, Reference):
            return super().update(t_s, measurement, reference)
        meas = self._arrays(measurement)
        if meas is None:
            return self._hold()
        vecs = reference.vectors()
        if vecs is None:
            return self._hold()
        rd, vd, ad, jd, sd = (np.array(x, dtype=np.float64) for x in vecs)
        o = self._o
        status = controller_step(float(t_s), meas[0], meas[1], meas[2], meas[3], meas[4], meas[5],
                                 rd, vd, ad, jd, sd, float(reference.yaw_rad), float(reference.yaw_rate_rad_s),
                                 float(reference.yaw_acc_rad_s2), bool(reference.maneuvering),
                                 self._p, self._st, o)
        if status:
            return self._hold()
        out = self.output_from_kernel(o)
        self._last = out
        return out
