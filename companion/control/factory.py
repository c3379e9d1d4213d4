"""One constructor for every controller: ``make_controller("A"|"B"|"C"|"D"|"E", vehicle, ...)``.

A, B and C are the geometric controller of ch. 3 (``GeometricController``);
D and E are the MPC controllers of ch. 4 (``companion.control.mpc``, imported
only when asked for). All satisfy ``companion.control.interface.Controller``:
``reset(t_s, measurement=None, reference=None)`` and
``update(t_s, measurement, reference: Reference) -> ControlOutput``.
"""
from __future__ import annotations

CONTROLLERS = ("A", "B", "C", "D", "E")


def make_controller(name: str, vehicle, *, model_scale: float = 0.9, rate_hz: float = 100.0,
                    gains=None, **options):
    """Build controller ``name`` for ``vehicle``.

    Parameters
    ----------
    name : {"A", "B", "C", "D", "E"}
    vehicle : VehicleParams
        True vehicle parameters (the controller scales its model by ``model_scale``).
    model_scale : float
        Factor on m^q, m^p, J^q in the control equations (0.9 in the thesis).
    rate_hz : float
        Controller rate [Hz].
    gains : ControllerGains or path, optional
        Table 3.2 gains of the geometric controller (A-C; Table 3.2 if None). D and E
        do not take them (their tuning is the MPC weight file), so they are not passed on.
    **options
        Keyword arguments of that controller's constructor (``GeometricController``:
        ``swing_period_s``, ``pendulum_length_m``, ``attitude_rate_hz``; ``MPCController``:
        ``weights``, ``horizon``, ...). An option the controller does not take is a ``TypeError``.
        A-C also take ``compiled`` (default True): build ``kernel_c.KernelGeometricController``,
        whose single-rate step is one compiled call with the Python path's outputs
        (tests/unit/companion/test_control_kernel_c.py, tests/unit/sim_bridge/test_fast_loop.py); False: the Python
        ``GeometricController``.
    """
    key = str(name).strip().upper()
    if key in ("A", "B", "C"):
        from companion.control.gains import ControllerGains
        from companion.control import geometric
        cls = geometric.GeometricController
        if options.pop("compiled", True):
            from companion.control.kernel_c import KernelGeometricController as cls
        if gains is None or isinstance(gains, (str, bytes)) or hasattr(gains, "__fspath__"):
            gains = ControllerGains.from_toml(gains)
        return cls(vehicle, gains, variant=key, model_scale=model_scale,
                                   rate_hz=rate_hz, **options)
    if key in ("D", "E"):
        from companion.control.mpc import MPCController
        return MPCController(vehicle, variant=key, model_scale=model_scale, rate_hz=rate_hz, **options)
    raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {name!r}")
