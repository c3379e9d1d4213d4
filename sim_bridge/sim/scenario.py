"""Closed-loop scenarios of thesis sec. 3.4: a scenario file and the ``simulate`` loop.

A scenario says which vehicle flies (vehicle file plus overrides: cable length,
payload mass, gravity, motor lag), with which gains, from which initial state
(quadrotor velocity, payload swing disturbance), along which schedule (inline
``[[maneuver]]`` tables or a schedule file; none = hold the start position),
under which disturbances (``[plant]``: wind, impulse) and measurement noise,
for how long. Built-in scenarios ``sim1``, ``sim2``, ``sim3`` (sec. 3.4.3) ship
in ``sim_bridge/scenarios/``.

Scenario TOML (all keys optional except where noted; SI, NED)::

    name = "sim2"
    description = "..."
    duration_s = 10.0
    controller_rate_hz = 100.0     # controller runs at this fixed rate; command held between
    attitude_rate_hz = 1000.0      # optional: attitude stage (inner loop) at a higher rate
    physics_dt_s = 0.001           # plant RK4 step (1 kHz)
    record_rate_hz = 200.0         # history rows per second (the thesis's 200 points/s)
    payload_source = "direct"      # "direct" (noisy measurement, sec. 3.4.3), "camera" (angles, sec. 5.3)
                                   # or "image" (rendered frames, marker detection: sim_bridge.camera.image_loop)
    [vehicle]
    file = "pelican.toml"          # relative to this file; default: the shipped Pelican (Table 3.1)
    gravity_m_s2 = 9.8             # overrides
    cable_length_m = 1.0           # l_1^0
    payload_mass_kg = 0.4
    motor_tau_up_s = 0.0
    motor_tau_down_s = 0.0
    [controller]
    gains_file = "..."             # default: Table 3.2
    model_scale = 0.9              # factor on m^q, m^p, J^q in the control law
    [initial]
    quad_position_m = [0, 0, 0]
    quad_velocity_m_s = [6, 0, 0]
    payload_relative_velocity_m_s = [0, 0, 0]   # v^p - v^q at t = 0 (swing disturbance)
    [noise]
    enabled = true
    seed = 1
    sigma_position_m = 0.005
    sigma_velocity_m_s = 0.02
    cutoff_hz = 31.8
    [plant]                        # sim_bridge.plant.config.PlantConfig fields (wind, impulse, ...)
    [stop]                         # sim_bridge.sim.stop: how the flight stops moving
    mode = "shaped"                # "shaped" (default), "hold" (PX4-like braking) or "none"
    at_s = 6.0                     # interrupt here (as Ctrl-C); default: the end of a schedule ending moving
    kind = "schedule"              # the stop's shaper: the schedule's, or zv, 2ei, ...
    target = "closed_loop"         # the period it shapes for: the closed loop's swing mode, or "schedule"
    schedule = "file.toml"         # or inline [shaper] and [[maneuver]] tables (companion.schedule)

The shaper's period defaults to the vehicle's T_d of eq. (3.20), the same value
the controller's swing prediction uses.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from companion.config import Reader, data_path, load_toml
from companion.pendulum import point_mass_length
from companion.schedule import Schedule, load_schedule


def _builtin_names() -> tuple[str, ...]:
    d = data_path("", "sim_bridge", "scenarios")
    try:
        names = sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        names = []
    return tuple(names) or ("sim1", "sim2", "sim3")


#: built-in scenarios: every TOML file in sim_bridge/scenarios/ (sim1-sim3: sec. 3.4.3)
BUILTIN = _builtin_names()
PAYLOAD_SOURCES = ("direct", "camera", "image")

_TOP = {"name", "description", "duration_s", "controller_rate_hz", "attitude_rate_hz", "physics_dt_s", "record_rate_hz",
        "payload_source", "vehicle", "controller", "initial", "noise", "plant", "schedule", "shaper",
        "maneuver", "camera", "stop"}
_VEHICLE = {"file", "gravity_m_s2", "cable_length_m", "payload_mass_kg", "quad_mass_kg",
            "motor_tau_up_s", "motor_tau_down_s"}
_CONTROLLER = {"gains_file", "model_scale"}
_INITIAL = {"quad_position_m", "quad_velocity_m_s", "payload_relative_velocity_m_s"}
_NOISE = {"enabled", "seed", "sigma_position_m", "sigma_velocity_m_s", "cutoff_hz"}
_STOP = {"mode", "at_s", "kind", "target", "max_duration_s", "max_acceleration_m_s2", "max_jerk_m_s3"}
#: ``[stop] mode``: shaped stop (companion.shaped_stop), PX4-like HOLD braking, or none (the last
#: maneuver's constant-acceleration extension, eq. (2.30), as the thesis's Sims 3, 5, 6 fly)
STOP_MODES = ("shaped", "hold", "none")
#: ``[stop] target``: the period the stop is shaped for, the swing mode of the closed loop with the controller
#: flown (companion.closed_loop_mode, as adaptive shaping aims) or the schedule's own (the pendulum's)
STOP_TARGETS = ("closed_loop", "schedule")


def builtin_path(name: str) -> Path:
    """Path of a built-in scenario file (``sim1`` ... ``sim6``)."""
    return data_path(f"{name}.toml", "sim_bridge", "scenarios")


@dataclass(frozen=True)
class Scenario:
    """One closed-loop simulation setup (see the module docstring for the TOML form)."""

    name: str = "scenario"
    description: str = ""
    duration_s: float = 10.0
    controller_rate_hz: float = 100.0
    attitude_rate_hz: float | None = None
    physics_dt_s: float = 0.001
    record_rate_hz: float = 200.0
    payload_source: str = "direct"
    vehicle_file: str | None = None
    vehicle_overrides: Mapping[str, float] = field(default_factory=dict)
    gains_file: str | None = None
    model_scale: float = 0.9
    quad_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quad_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    payload_relative_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_enabled: bool = True
    noise_seed: int = 1
    sigma_position_m: float = 0.005
    sigma_velocity_m_s: float = 0.02
    noise_cutoff_hz: float = 31.8
    plant: Mapping[str, Any] = field(default_factory=dict)
    schedule: Schedule | None = None               # the validated schedule (its own source), or None = hold
    camera: Mapping[str, Any] = field(default_factory=dict)
    #: ``[stop]``: ``mode`` (STOP_MODES), ``at_s`` (interrupt time), ``kind`` (stop shaper), ``max_duration_s``
    stop: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<scenario>"

    def replace(self, **changes: Any) -> "Scenario":
        """Copy with fields changed."""
        return dataclasses.replace(self, **changes)

    def with_vehicle(self, **overrides: float) -> "Scenario":
        """Copy with vehicle overrides added (``cable_length_m``, ``payload_mass_kg``, ...)."""
        unknown = sorted(set(overrides) - (_VEHICLE - {"file"}))
        if unknown:
            raise ValueError(f"with_vehicle: unknown override(s) {unknown}")
        return self.replace(vehicle_overrides={**self.vehicle_overrides, **overrides})

    # -- loading ---------------------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path) -> "Scenario":
        """A built-in scenario by name (``sim1``..``sim3``) or a scenario TOML file."""
        s = str(name_or_path)
        path = builtin_path(s) if s in BUILTIN else Path(s)
        return cls.from_toml(path)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scenario":
        path = Path(path)
        data = load_toml(path, f"scenario file (built-in: {', '.join(BUILTIN)})")
        return cls.from_dict(data, source=str(path), base_dir=path.parent)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<scenario>",
                  base_dir: str | Path | None = None) -> "Scenario":
        r = Reader(data, source)
        r.section(None, _TOP)
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        kw: dict[str, Any] = {"source": source}
        for key in ("name", "description"):
            if key in data:
                kw[key] = str(data[key])
        for key in ("duration_s", "controller_rate_hz", "attitude_rate_hz", "physics_dt_s", "record_rate_hz"):
            if key in data:
                kw[key] = r.positive(None, key)
        if "payload_source" in data:
            kw["payload_source"] = r.choice(None, "payload_source", PAYLOAD_SOURCES)
        veh = dict(r.section("vehicle", _VEHICLE))
        if "file" in veh:
            kw["vehicle_file"] = str((base / r.string("vehicle", "file")).resolve())
            veh.pop("file")
        kw["vehicle_overrides"] = {k: r.nonnegative("vehicle", k) for k in veh}
        ctl = r.section("controller", _CONTROLLER)
        if "gains_file" in ctl:
            kw["gains_file"] = str((base / r.string("controller", "gains_file")).resolve())
        if "model_scale" in ctl:
            kw["model_scale"] = r.positive("controller", "model_scale")
        for k in r.section("initial", _INITIAL):
            kw[k] = r.vec3("initial", k)
        noi = r.section("noise", _NOISE)
        if "enabled" in noi:
            kw["noise_enabled"] = r.boolean("noise", "enabled")
        if "seed" in noi:
            kw["noise_seed"] = r.integer("noise", "seed", minimum=0)
        for k, name in (("sigma_position_m", "sigma_position_m"), ("sigma_velocity_m_s", "sigma_velocity_m_s"),
                        ("cutoff_hz", "noise_cutoff_hz")):
            if k in noi:
                kw[name] = r.nonnegative("noise", k)
        plant = r.section("plant")
        if plant:
            from sim_bridge.plant.config import PlantConfig
            PlantConfig.from_dict(plant, source=source)                   # validate now
        kw["plant"] = dict(plant)
        kw["camera"] = dict(r.section("camera"))
        st = r.section("stop", _STOP)
        stop: dict[str, Any] = {}
        if "mode" in st:
            stop["mode"] = r.choice("stop", "mode", STOP_MODES)
        if "at_s" in st:
            stop["at_s"] = r.nonnegative("stop", "at_s")
        if "kind" in st:
            from companion.shaping import SHAPER_KINDS
            stop["kind"] = r.choice("stop", "kind", ("schedule",) + SHAPER_KINDS)
        if "target" in st:
            stop["target"] = r.choice("stop", "target", STOP_TARGETS)
        for key in ("max_duration_s", "max_acceleration_m_s2", "max_jerk_m_s3"):
            if key in st:
                stop[key] = r.positive("stop", key)
        kw["stop"] = stop
        sched = data.get("schedule")
        if sched is not None and ("maneuver" in data or "shaper" in data):
            raise ValueError(f"{source}: give either schedule = FILE or inline [shaper]/[[maneuver]], not both")
        if sched is not None:
            spath = (base / str(sched)).resolve()
            kw["schedule"] = load_schedule(spath)
        elif "maneuver" in data:
            sd = {"shaper": data.get("shaper", {"kind": "none"}), "maneuver": data["maneuver"]}
            kw["schedule"] = Schedule.from_dict(sd, source=source)
        return cls(**kw)

    # -- derived objects ---------------------------------------------------------
    def vehicle(self):
        """The true vehicle: the vehicle file with this scenario's overrides."""
        from companion.params import VehicleParams

        v = VehicleParams.from_toml(self.vehicle_file)
        o = dict(self.vehicle_overrides)
        if "cable_length_m" in o:
            v = v.with_cable(0, unstretched_length_m=o.pop("cable_length_m"))
        names = {"gravity_m_s2": "gravity_m_s2", "payload_mass_kg": "payload_mass_kg",
                 "quad_mass_kg": "quad_mass_kg", "motor_tau_up_s": "motor_tau_up_s",
                 "motor_tau_down_s": "motor_tau_down_s"}
        return v.replace(**{names[k]: val for k, val in o.items()}) if o else v

    def plant_config(self):
        from sim_bridge.plant.config import PlantConfig

        return PlantConfig.from_dict({"physics_dt_s": self.physics_dt_s, **self.plant}, source=self.source)

    def make_scheduler(self, vehicle):
        """A ``ManeuverScheduler`` for the schedule, or None to hold the start position."""
        if self.schedule is None:
            return None
        from companion.schedule import ManeuverScheduler

        return ManeuverScheduler(self.schedule, period_s=vehicle.swing_period_s, g=vehicle.gravity_m_s2)

    @property
    def maneuver_end_s(self) -> float:
        """End of the last maneuver [s] (0 when the scenario only holds position)."""
        if self.schedule is None:
            return 0.0
        return max(m.end_s for m in self.schedule.maneuvers)


@dataclass
class RunResult:
    """Output of :func:`simulate`: history columns and the metrics of ``companion.metrics``."""

    history: dict[str, np.ndarray]
    metrics: dict[str, Any]
    error: str | None = None


def _make_payload_source(scenario: Scenario, vehicle, noise, image_options: Mapping | None = None):
    """``(measure, stats)``: ``measure(t, state, last_output, last_sample) -> measurement`` (a ``Measurement``
    or its mapping) for the payload source and ``stats() -> dict`` of metrics it adds.

    ``"direct"``: the plant's payload state plus the sec. 3.4.3 noise.
    ``"camera"``: the downward camera of sec. 5.3 (``sim_bridge.camera.angles.CameraModel``,
    options from the scenario's ``[camera]`` table: ``rate_hz``, ``noise_std_tan``,
    ``dropout_probability``, ``seed``) feeding ``CameraPayloadSource`` (eqs. (5.1)-(5.10)
    with its stale-data fallback; options in ``[camera.estimator]``:
    ``velocity_filter_tau_s``, ``max_stale_s``).
    ``"image"``: rendered frames, marker detection and estimation
    (``sim_bridge.camera.image_loop.ImageLoop``; ``image_options``: ``camera_file``,
    ``measurement``, ``estimator``; ``[camera.estimator]`` as for ``"camera"``).
    """
    if scenario.payload_source == "direct":
        return (lambda t, state, last_out, last_sample: noise.measure(t, state)), dict
    cam_opts = dict(scenario.camera)
    est_opts = dict(cam_opts.pop("estimator", {}))
    if scenario.payload_source == "image":
        from sim_bridge.camera.image_loop import ImageLoop
        loop = ImageLoop(vehicle, ground_down_m=None, start_down_m=scenario.quad_position_m[2],
                         estimator_options=est_opts, **dict(image_options or {}))
        return loop.measure, loop.stats
    from companion.estimation.camera import CameraPayloadSource
    from sim_bridge.camera.angles import CameraModel

    cam = CameraModel(vehicle, **cam_opts)
    src = CameraPayloadSource(vehicle, **est_opts)

    def measure(t, state, last_out, last_sample):
        m = state.measurement()
        q = (m.quad_position, m.quad_velocity, m.quad_quaternion, m.quad_body_rate)
        obs = cam.observe(t, state)
        if obs is not None:
            src.camera_sample(t, obs[0], obs[1], *q)
        pos, vel, _ = src.measurement(t, *q, controller_output=last_out, reference=last_sample)
        return m.with_payload(pos, vel)

    return measure, dict


def _stop_closed_loop(scenario, vehicle, controller, gains, adaptive):
    """``[stop] target = "closed_loop"``: pendulum period -> the closed loop's swing period to shape the stop for
    (None when the schedule's periods already are the closed loop's, adaptive shaping aiming there, or when the
    target is the schedule's)."""
    if scenario.stop.get("target", "closed_loop") != "closed_loop":
        return None
    if adaptive is not None and adaptive.closed_loop is not None:
        return None

    from functools import partial

    from companion.closed_loop_mode import closed_loop_period_s
    return partial(closed_loop_period_s, vehicle, controller, rate_hz=scenario.controller_rate_hz,
                   model_scale=scenario.model_scale, gains=gains)


@dataclass(frozen=True)
class _TickPlan:
    """The loop's clock: controller calls at ``tick_rate_hz`` (the attitude stage's rate when it runs faster),
    the outer loop every ``outer_every`` ticks, ``sub`` history rows (and plant advances of ``dt_sub_s``) per
    tick, a row every ``rec_every`` ticks."""

    tick_rate_hz: float
    outer_every: int
    n_ticks: int
    sub: int
    rec_every: int
    dt_sub_s: float
    n_rows: int

    @classmethod
    def of(cls, scenario: Scenario) -> "_TickPlan":
        rate = scenario.controller_rate_hz
        tick_rate = scenario.attitude_rate_hz or rate                    # rate of controller calls
        outer_every = max(1, int(round(tick_rate / rate)))
        # enough ticks to cover duration_s (a rate that does not divide it, e.g. 333.3 Hz, must not stop
        # short of the duration, which compute_metrics would report as an unstable, early-stopped run)
        n_ticks = int(math.ceil(scenario.duration_s * tick_rate - 1e-6))
        sub = max(1, int(round(scenario.record_rate_hz / tick_rate)))    # history rows per tick (>= 1)
        rec_every = max(1, int(round(tick_rate / scenario.record_rate_hz)))
        return cls(tick_rate_hz=tick_rate, outer_every=outer_every, n_ticks=n_ticks, sub=sub, rec_every=rec_every,
                   dt_sub_s=1.0 / (tick_rate * sub), n_rows=(n_ticks // rec_every + 1) * sub + 8)


class _Rows:
    """The history as it is recorded: the plant's columns (``HistoryRecorder``), the ``SIM_EXTRA_COLUMNS``
    (reference, xy error, control values) and, with a path, the CSV streamed row by row."""

    def __init__(self, plan: _TickPlan, n_cables: int, history_path=None):
        from companion import history_schema as hs
        from companion.flightlog import RowLog
        from sim_bridge.sim.history import HistoryRecorder

        self.rec = HistoryRecorder(capacity=plan.n_rows)
        self.cols = cols = hs.SIM_EXTRA_COLUMNS
        self.c_ref_p, self.c_ref_v = hs.span(cols, "ref_x_m", 3), hs.span(cols, "ref_vx_m_s", 3)
        self.c_xy, self.c_swing, self.c_man = (cols.index(c) for c in ("xy_error_m", "ref_swing_angle_deg",
                                                                         "maneuvering"))
        self.c_ctl = hs.span(cols, hs.CONTROL_COLUMNS[0], len(hs.CONTROL_COLUMNS))
        self.control_values = hs.control_values
        self.extras = np.full((plan.n_rows, len(cols)), np.nan)
        self.ex_row = np.full(len(cols), np.nan)
        self.stream = RowLog(hs.sim_columns(n_cables), history_path) if history_path is not None else None
        self.n_rec = 0

    def tick(self, t, plant, state, out, rp, rv, maneuvering) -> None:
        """The row of a controller tick: ``state`` (taken before the command) against the reference ``rp, rv``."""
        ex = self.ex_row
        ex[self.c_ref_p] = rp
        ex[self.c_ref_v] = rv
        ex[self.c_swing] = out.diagnostics.get("ref_swing_angle_deg", 0.0)
        ex[self.c_man] = maneuvering
        ex[self.c_ctl] = self.control_values(out)
        qp = state.quad_position
        ex[self.c_xy] = math.hypot(qp[0] - rp[0], qp[1] - rp[1])
        self._append(t, plant)

    def between(self, t, plant, rp) -> None:
        """A row between ticks: the plant now, the tick's reference and command (the xy error renewed)."""
        qp = plant.state.quad_position
        self.ex_row[self.c_xy] = math.hypot(qp[0] - rp[0], qp[1] - rp[1])
        self._append(t, plant)

    def _append(self, t, plant) -> None:
        self.rec.record(t, plant)
        self.extras[self.n_rec] = self.ex_row
        self.n_rec += 1
        if self.stream is not None:
            self.stream.append(np.concatenate([self.rec.last_row(), self.ex_row]))

    def history(self, compiled: bool) -> dict[str, np.ndarray]:
        """The history columns; the stream closed (rows of the compiled loop, which ran in a few ms per
        simulated minute, are written now)."""
        history = self.rec.columns()
        for c, name in enumerate(self.cols):
            history[name] = self.extras[:self.n_rec, c].copy()
        if self.stream is not None:
            if compiled:
                for row in np.column_stack([history[name] for name in self.stream.names]):
                    self.stream.append(row)
            self.stream.close()
        return history


class _References:
    """The reference of each outer tick: the stop's once it is active, else the scheduler's (Algorithm 4),
    else the hold of the start position; adaptive shaping sees every outer tick's measurement."""

    def __init__(self, hold_ref, scheduler, stopper, adaptive, ctrl):
        from companion.control.interface import Reference

        self._from_scheduler = Reference.from_scheduler      # bound once: called every outer tick
        self.hold_ref, self.scheduler, self.stopper, self.adaptive, self.ctrl = (hold_ref, scheduler, stopper,
                                                                                  adaptive, ctrl)
        self.ref, self.sample, self.maneuvering = hold_ref, None, False

    def update(self, t: float, meas) -> None:
        if self.adaptive is not None:
            self.adaptive.update(t, meas)
        if self.stopper.active(t):
            self.ref, self.sample, self.maneuvering = self.stopper.reference(t, meas, self.sample)
        elif self.scheduler is not None:
            sched_out = self.scheduler.reference(t, meas.quad_position, meas.quad_velocity)
            self.ref = self._from_scheduler(sched_out)
            self.sample, self.maneuvering = sched_out.sample, sched_out.maneuvering
            if self.adaptive is not None and sched_out.new_maneuver:
                self.adaptive.on_new_maneuver(self.ctrl)

    def position_velocity(self):
        """The reference position and velocity of the history rows."""
        if self.sample is not None:
            return self.sample.position, self.sample.velocity
        return self.hold_ref.position, self.hold_ref.velocity


def _make_controller(scenario: Scenario, controller: str, vehicle, scheduler, controller_options):
    """``make_controller`` for the scenario: A-C run their attitude stage at ``attitude_rate_hz`` and predict the
    swing with the T_d and l the shaper was designed with (sec. 3.3.1.1)."""
    from companion.control.factory import make_controller

    opts = dict(controller_options or {})
    if str(controller).upper() in ("A", "B", "C"):
        if scenario.attitude_rate_hz:
            opts.setdefault("attitude_rate_hz", scenario.attitude_rate_hz)
        period = getattr(scheduler, "period_s", None)
        if period is not None and abs(period - vehicle.swing_period_s) > 1e-9:
            opts.setdefault("swing_period_s", period)
            opts.setdefault("pendulum_length_m", point_mass_length(period, vehicle.gravity_m_s2))
    return make_controller(controller, vehicle, model_scale=scenario.model_scale,
                           rate_hz=scenario.controller_rate_hz, gains=scenario.gains_file, **opts)


def _make_noise(scenario: Scenario, noise: bool | None, seed: int | None):
    """The payload measurement noise of sec. 3.4.3 (the scenario's, or the overridden switch and seed)."""
    from sim_bridge.plant.payload_noise import PayloadMeasurementNoise

    enabled = scenario.noise_enabled if noise is None else bool(noise)
    return PayloadMeasurementNoise(scenario.noise_seed if seed is None else int(seed),
                                   sigma_position_m=scenario.sigma_position_m,
                                   sigma_velocity_m_s=scenario.sigma_velocity_m_s,
                                   cutoff_hz=scenario.noise_cutoff_hz, enabled=enabled)


def _make_adaptive(scenario: Scenario, scheduler, vehicle, controller: str, adapt_target: str):
    """Beyond the thesis: ``[shaper] adapt = true`` shapes each maneuver with the in-flight T_d estimate, for the
    closed loop's swing mode (``adapt_target = "closed_loop"``) or the pendulum's; None without it."""
    if scheduler is None or not scheduler.adapt:
        return None
    from companion.adaptive_shaping import AdaptiveShaping

    predictor = None
    if adapt_target == "closed_loop":    # shape for the closed loop's swing mode
        from companion.closed_loop_mode import ClosedLoopPredictor
        predictor = ClosedLoopPredictor(vehicle, str(controller).upper(), rate_hz=scenario.controller_rate_hz,
                                        model_scale=scenario.model_scale, gains=scenario.gains_file)
    return AdaptiveShaping(scheduler, vehicle.cables[0].quad_attachment_m, vehicle.gravity_m_s2,
                           true_period_s=vehicle.swing_period_s, closed_loop=predictor)


@dataclass(frozen=True)
class _Run:
    """One :func:`simulate` run, set up: the plant and what closes the loop around it."""

    scenario: Scenario
    controller: str                  # "A".."E"
    plant: Any
    ctrl: Any
    sensor: Any                      # PayloadMeasurementNoise
    measure: Callable                # (t, state, last output, last sample) -> measurement
    source_stats: Callable           # () -> metrics of the payload source
    scheduler: Any                   # ManeuverScheduler or None (hold)
    adaptive: Any                    # AdaptiveShaping or None
    stopper: Any                     # sim_bridge.sim.stop.Stopper
    r0: np.ndarray                   # start position (NED) [m]
    plan: _TickPlan
    rows: _Rows
    compiled: bool                   # the ticks run in fast_loop's compiled blocks


def _set_up(scenario: Scenario, controller: str, *, noise, seed, controller_options, image_options, history_path,
            compiled_loop, adapt_target) -> _Run:
    """Plant, scheduler, controller, measurement, adaptive shaping, tick plan, history rows and stop, in the
    order :func:`simulate` has always built them; which loop runs (``compiled_loop``, ``fast_loop.eligible``)."""
    from sim_bridge.plant.dynamics import Plant
    from sim_bridge.sim import fast_loop
    from sim_bridge.sim.stop import Stopper

    vehicle = scenario.vehicle()
    plant = Plant(vehicle, scenario.plant_config())
    plant.reset(scenario.quad_position_m, scenario.quad_velocity_m_s, scenario.payload_relative_velocity_m_s)
    scheduler = scenario.make_scheduler(vehicle)
    ctrl = _make_controller(scenario, controller, vehicle, scheduler, controller_options)
    sensor = _make_noise(scenario, noise, seed)
    measure, source_stats = _make_payload_source(scenario, vehicle, sensor, image_options)
    r0 = np.array(scenario.quad_position_m, dtype=float)
    if scheduler is not None:
        scheduler.start(r0)
    adaptive = _make_adaptive(scenario, scheduler, vehicle, controller, adapt_target)
    plan = _TickPlan.of(scenario)
    rows = _Rows(plan, plant.n_cables, history_path)
    ctrl.reset(0.0, None, None)
    stopper = Stopper(scenario, scheduler, vehicle, r0, 1.0 / scenario.controller_rate_hz,
                      closed_loop=_stop_closed_loop(scenario, vehicle, controller, scenario.gains_file, adaptive))
    compiled = (compiled_loop is not False and not stopper.due_within(plan.n_ticks / plan.tick_rate_hz)
                and fast_loop.eligible(scenario, ctrl, plant, adaptive, plan.outer_every))
    if compiled_loop and not compiled:
        raise ValueError("compiled_loop=True: this run needs the Python loop (sim_bridge.sim.fast_loop.eligible)")
    return _Run(scenario=scenario, controller=str(controller).upper(), plant=plant, ctrl=ctrl, sensor=sensor,
                measure=measure, source_stats=source_stats, scheduler=scheduler, adaptive=adaptive,
                stopper=stopper, r0=r0, plan=plan, rows=rows, compiled=compiled)


def _fly(run: _Run, progress) -> str | None:
    """The closed loop, tick by tick: measure, reference (each outer tick), control, record, advance the plant
    to the next tick with the command held. Returns the error of a diverging plant (which ends the run)."""
    from companion.control.interface import Reference

    plant, ctrl, plan, rows = run.plant, run.ctrl, run.plan, run.rows
    refs = _References(Reference.hold(run.r0), run.scheduler, run.stopper, run.adaptive, ctrl)
    n_ticks, sub, dt_sub = plan.n_ticks, plan.sub, plan.dt_sub_s
    next_progress = 0.05
    out = None
    for k in range(n_ticks + 1):
        t = k / plan.tick_rate_hz
        state = plant.state
        meas = run.measure(t, state, out, refs.sample)
        if k % plan.outer_every == 0:
            refs.update(t, meas)
        out = ctrl.update(t, meas, refs.ref)
        record = k % plan.rec_every == 0 or k == n_ticks      # the final state is always recorded
        if record:
            rp, rv = refs.position_velocity()
            rows.tick(t, plant, state, out, rp, rv, refs.maneuvering)
        if k == n_ticks:
            break
        try:
            for j in range(sub):
                plant.step(dt_sub, out.rpm)
                if record and j + 1 < sub:
                    rows.between(t + (j + 1) * dt_sub, plant, rp)
        except (RuntimeError, ValueError) as exc:
            return f"plant diverged at t = {plant.time_s:.3f} s: {exc}"
        if progress is not None and (k + 1) / n_ticks >= next_progress:
            progress((k + 1) / n_ticks)
            next_progress += 0.05
    return None


def _fly_compiled(run: _Run, progress) -> str | None:
    """The same ticks in ``fast_loop``'s compiled blocks (identical numbers); rows straight into the history."""
    from sim_bridge.sim import fast_loop

    plan, rows = run.plan, run.rows
    rows.n_rec, error = fast_loop.run(plant=run.plant, ctrl=run.ctrl, sensor=run.sensor, scheduler=run.scheduler,
                                      r0=run.r0, rec=rows.rec, extras=rows.extras, cols=rows.cols,
                                      n_ticks=plan.n_ticks, tick_rate=plan.tick_rate_hz, sub=plan.sub,
                                      rec_every=plan.rec_every, dt_sub=plan.dt_sub_s, progress=progress)
    return error


def _result(run: _Run, error: str | None, wall0: float) -> RunResult:
    """History and metrics (``companion.metrics``, the payload source's, adaptive shaping's and the stop's)."""
    from companion.metrics import compute_metrics

    sc = run.scenario
    history = run.rows.history(compiled=run.compiled)
    metrics = compute_metrics(history, controller=run.controller, scenario=sc.name,
                              maneuver_end_s=run.stopper.maneuver_end_s(sc.maneuver_end_s),
                              duration_s=sc.duration_s,
                              wall_time_s=time.perf_counter() - wall0, diverged=error is not None)
    metrics.update(run.source_stats())
    if run.adaptive is not None:
        metrics.update(run.adaptive.metrics())
    metrics.update(run.stopper.metrics(history))
    return RunResult(history=history, metrics=metrics, error=error)


def simulate(scenario: Scenario, controller: str = "C", *, noise: bool | None = None, seed: int | None = None,
             progress: Callable[[float], None] | None = None, controller_options: Mapping | None = None,
             payload_source: str | None = None, image_options: Mapping | None = None, history_path=None,
             compiled_loop: bool | None = None, adapt_target: str = "closed_loop") -> RunResult:
    """Fly ``scenario`` in closed loop with Controller ``controller`` (A..E).

    The loop, top to bottom: at every controller tick ``t_k = k / rate`` the
    (noisy) measurement is taken from the plant, the scheduler gives the
    reference, the controller computes the motor command, and the plant is
    advanced to ``t_{k+1}`` with that command held (RK4 at ``physics_dt_s``
    inside), recording history rows at ``record_rate_hz``: set up (``_set_up``), fly (``_fly``, the
    loop read top to bottom, or its compiled twin), results (``_result``).

    Parameters
    ----------
    scenario : Scenario
    controller : str
        ``"A"``, ``"B"``, ``"C"`` (ch. 3) or ``"D"``, ``"E"`` (ch. 4).
    noise : bool, optional
        Override the scenario's measurement-noise switch.
    seed : int, optional
        Override the noise seed.
    progress : callable, optional
        Called with the completed fraction (0..1) about 20 times.
    controller_options : mapping, optional
        Extra keyword arguments for ``make_controller``.
    payload_source : {"direct", "camera", "image"}, optional
        Override the scenario's payload source.
    image_options : mapping, optional
        For ``"image"``: ``camera_file`` (camera TOML, default the shipped one),
        ``measurement`` (``"angles"`` or ``"pnp"``), ``estimator`` (``"thesis"`` or
        ``"kalman"``), ``seed`` (frame noise/dropouts).
    history_path : path, optional
        Also stream the history to this CSV as it is recorded (``companion.flightlog.RowLog``,
        ``history_schema.sim_columns``; flushed at least every 0.5 s), so a killed run leaves its rows.
    compiled_loop : bool, optional
        None (default): run the ticks in compiled blocks (``sim_bridge.sim.fast_loop``, the same
        numbers) when the run allows it (``fast_loop.eligible``), else the Python loop (``_fly``);
        False: the Python loop; True: the compiled loop or ``ValueError``.

    adapt_target : {"closed_loop", "pendulum"}
        ``[shaper] adapt = true``: shape for the closed loop's swing mode of the estimated pendulum
        (``companion.closed_loop_mode``, default) or for the pendulum's own period.

    Returns
    -------
    RunResult
        ``history`` (columns with units in their names) and ``metrics``
        (``companion.metrics.compute_metrics``). A diverging plant ends the
        run early; ``metrics["stable"]`` is then False and ``error`` says why.
    """
    wall0 = time.perf_counter()
    if payload_source is not None:
        if payload_source not in PAYLOAD_SOURCES:
            raise ValueError(f"payload_source must be one of {PAYLOAD_SOURCES}, got {payload_source!r}")
        scenario = scenario.replace(payload_source=payload_source)
    run = _set_up(scenario, controller, noise=noise, seed=seed, controller_options=controller_options,
                  image_options=image_options, history_path=history_path, compiled_loop=compiled_loop,
                  adapt_target=adapt_target)
    error = _fly_compiled(run, progress) if run.compiled else _fly(run, progress)
    return _result(run, error, wall0)
