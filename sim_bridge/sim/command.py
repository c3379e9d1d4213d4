"""``slungload sim SCENARIO --controller A|B|C|D|E --out DIR``: one closed-loop simulation.

Writes ``metrics.json``, ``history.csv`` and PNG figures (swing angle with
Controller C's reference swing, XY tracking error, top view, oscillation force,
position force, motor thrusts). Several controllers (``--controller A,B,C``)
give one sub-directory each plus comparison figures, as in thesis Figs. 3.5-3.15.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "run a closed-loop simulation (built-in sim1-sim3 of thesis sec. 3.4.3, sim4-sim6 of sec. 4.3, or a scenario TOML)"
DESCRIPTION = HELP + """

SCENARIO is a built-in (sim1-sim3: thesis sec. 3.4.3; sim4-sim6: sec. 4.3, noise off)
or a scenario TOML file (format: sim_bridge/sim/scenario.py).
With several controllers (--controller A,B,C) each run's metrics.json and history.csv
go in DIR/<controller>/, a side-by-side metrics_all.json and the shared plots in DIR.
Outputs in --out (default runs/sim-SCENARIO-CONTROLLERS, a new numbered folder
per rerun): metrics.json, history.csv, swing_angle.png, xy_error.png,
top_view.png, oscillation_force.png, position_force.png, motor_thrusts.png.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="sim1 ... sim6 or a scenario TOML file")
    p.add_argument("--controller", default="C",
                   help="A, B, C (ch. 3) or D, E (ch. 4 MPC); a comma list (A,B,C) compares them (default C)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: runs/sim-SCENARIO-CONTROLLER, "
                   "numbered -2, -3, ... instead of overwriting an earlier run)")
    p.add_argument("--no-noise", action="store_true", help="exact payload measurements")
    p.add_argument("--seed", type=int, default=None, help="measurement-noise seed (default: the scenario's)")
    p.add_argument("--payload-source", choices=("direct", "camera", "image"), default=None,
                   help="payload measurement: noisy direct (thesis sec. 3.4.3, default), the camera's angles of "
                        "sec. 5.3, or image (rendered frames, ArUco detection; docs/camera.md)")
    from companion.vision.options import add_image_payload_arguments
    add_image_payload_arguments(p, "with --payload-source camera/image (--estimator) or image")
    p.add_argument("--duration", type=float, default=None, help="override the scenario duration [s]")
    p.add_argument("--rate-hz", type=float, default=None, help="override the controller rate [Hz]")
    p.add_argument("--rate", dest="rate_hz", type=float, help=argparse.SUPPRESS)   # old spelling, still accepted
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="controller gains TOML for A-C (default: the scenario's, Table 3.2); "
                        "companion/data/gains_sampled.toml keeps C stable at 100-250 Hz (docs/controllers.md)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--video", action="store_true", help="also write scene.mp4 (third-person view) and, with "
                   "--payload-source image, camera.mp4 (camera view with the detection overlay)")


def _scenario(args: argparse.Namespace):
    """The scenario with the command line's overrides (duration, rate, gains, estimator) and the image
    options of ``--payload-source image`` (None otherwise); ValueError on a bad file."""
    from sim_bridge.sim.scenario import Scenario

    sc = Scenario.load(args.scenario)
    if args.duration is not None:
        sc = sc.replace(duration_s=float(args.duration))
    if args.rate_hz is not None:
        sc = sc.replace(controller_rate_hz=float(args.rate_hz))
    if args.gains is not None:
        from companion.control.gains import ControllerGains
        ControllerGains.from_toml(args.gains)                    # validate before flying
        sc = sc.replace(gains_file=str(Path(args.gains).resolve()))
    image_options = None
    if args.payload_source == "image":
        from companion.vision.camera_model import CameraConfig
        image_options = {"camera": CameraConfig.from_toml(args.camera_file), "measurement": args.measurement,
                         "estimator": args.estimator}
    elif args.estimator != "thesis":
        cam = dict(sc.camera)
        cam["estimator"] = {**dict(cam.get("estimator", {})), "estimator": args.estimator}
        sc = sc.replace(camera=cam)
    return sc, image_options


def _fly(sc, controller: str, args: argparse.Namespace, d: Path, image_options):
    """One controller's run into ``d``: history streamed, --video's MP4s; returns the ``RunResult``."""
    from sim_bridge.sim.scenario import simulate

    def progress(f):
        sys.stderr.write(f"\r[sim] {sc.name} controller {controller}: {100 * f:5.1f} %")
        sys.stderr.flush()
    cam_video = None
    opts = image_options
    if args.video and image_options is not None:
        from companion.vision.video import CameraVideo
        intr = image_options["camera"].intrinsics
        cam_video = CameraVideo(d / "camera.mp4", image_options["camera"].sensor.rate_hz,
                                (intr.width_px, intr.height_px))
        opts = {**image_options, "on_frame": lambda f, det: cam_video.add(f.image, det, f.t_s)}
    res = simulate(sc, controller, noise=False if args.no_noise else None, seed=args.seed, progress=progress,
                   payload_source=args.payload_source, image_options=opts,
                   history_path=d / "history.csv")   # streamed as it is recorded (a killed run leaves its rows)
    if args.video:
        from companion.vision.video import write_scene_video
        veh = sc.vehicle()
        write_scene_video(res.history, d / "scene.mp4", mount_m=veh.cables[0].quad_attachment_m,
                          arm_m=veh.arm_length_m)
        if cam_video is not None:
            cam_video.close()
    sys.stderr.write("\n")
    return res


def _summary(name: str, controller: str, m) -> str:
    """The one line per run on stdout (README's numbers)."""
    return (f"{name} {controller}: max swing {m['max_swing_deg']:.2f} deg, damp to 3 deg "
            f"{m['time_to_damp_3deg_s']} s, max XY error {m['max_xy_error_m']:.3f} m, "
            f"stable {m['stable']}, wall {m['wall_time_s']:.2f} s")


def run(args: argparse.Namespace) -> int:
    from companion.flightlog import write_json

    try:
        sc, image_options = _scenario(args)
    except ValueError as exc:
        print(f"slungload sim: {exc}", file=sys.stderr)
        return 2
    controllers = [c.strip().upper() for c in str(args.controller).split(",") if c.strip()]
    bad = [c for c in controllers if c not in ("A", "B", "C", "D", "E")]
    if bad or not controllers:
        print(f"slungload sim: --controller must be A, B, C, D or E (comma list), got {args.controller!r}",
              file=sys.stderr)
        return 2
    from companion.run_dir import run_dir
    out = run_dir(args.out, "sim", Path(args.scenario).stem, "".join(controllers))
    histories, all_metrics = {}, {}
    for c in controllers:
        d = out if len(controllers) == 1 else out / c
        res = _fly(sc, c, args, d, image_options)
        if res.error:
            print(f"[sim] controller {c}: {res.error}", file=sys.stderr)
        write_json(d / "metrics.json", res.metrics)
        histories[c], all_metrics[c] = res.history, res.metrics
        print(_summary(sc.name, c, res.metrics))
    if len(controllers) > 1:
        # each run's metrics.json (with every contract key) is in DIR/<controller>/;
        # the side-by-side summary gets its own name so it is never mistaken for one run's
        write_json(out / "metrics_all.json", all_metrics)
    if not args.no_plots:
        from companion.plots import plot_all
        plot_all(histories, out, sc.name)
    print(f"wrote {out}", file=sys.stderr)
    from companion.exitcodes import ExitCode
    # exit-code table: companion/exitcodes.py (7 = a run that is not stable)
    return int(ExitCode.OK if all(m["stable"] for m in all_metrics.values()) else ExitCode.UNSTABLE)
