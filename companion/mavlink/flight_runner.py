"""One flight runner for ``slungload fly`` and ``slungload hitl``: build, run, report, exit code.

:func:`run_flight` builds the :class:`~companion.mavlink.flight.Flight` from a ``FlightConfig``, installs the
SIGINT handling (:func:`sigint_handling`: a first Ctrl-C flies the shaped stop, a second holds at once,
``Flight.interrupt``), runs it beside its progress report (``flight_report.report_progress``), closes the
vehicle link and then the command's own side, and writes the report (:func:`write_report`: history.csv,
metrics.json, plots, flight.ulg, camera.mp4, scene.mp4). :func:`command_exit_code` maps a command's outcome to
its exit code (``companion.exitcodes``): the flight's own, 2 for input refused before it, 130 for a Ctrl-C
outside it.

What is one command's own comes in through a :class:`FlightSide`: ``fly``'s links and camera source, or
``hitl``'s vehicle beside the flight (the emulated one, its camera stream, its truth). This module imports
nothing of ``sim_bridge`` (``tests/unit/test_architecture.py``).
"""
from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Protocol

from companion.exitcodes import ExitCode
# imported with this module, before a command opens its links or starts its vehicle: a lockstep vehicle ticks
# at about real time until the companion streams, so an import at flight time would shift its start
from companion.mavlink.flight import Flight
from companion.mavlink.flight_report import flight_metrics, report_progress, write_flight_logs
from companion.mavlink.flight_safety import summary_lines
from companion.mavlink.link import COMPANION_COMPONENT_ID, COMPANION_SYSTEM_ID
from companion.mavlink.tasks import cancel_and_reap
from companion.mavlink.transport import open_link
from companion.params import VehicleParams


class FlightSide(Protocol):
    """What a command runs beside its flight (``fly``: links and camera; ``hitl``: the vehicle too)."""

    def started(self, flight) -> None:
        """The Flight is built and about to fly (``fly`` says where it flies)."""

    async def close(self) -> None:
        """After the flight, the vehicle link stopped: close what this side opened."""

    def metrics(self, result) -> dict[str, Any]:
        """This side's own metrics of the finished flight (merged into metrics.json)."""


@dataclass(frozen=True)
class FlightReport:
    """Where and how a finished flight is reported (``companion.mavlink.flight_report``)."""

    #: history.csv, metrics.json, figures go here; None: the metrics are computed, nothing is written
    log_dir: Path | None
    vehicle: VehicleParams
    scenario: str
    maneuver_end_s: float | None
    duration_s: float | None
    #: a thesis scenario's window: its metrics are those of the rows up to it (``flight_metrics``)
    window_end_s: float | None = None
    plots: bool = True
    #: scene.mp4 (third-person view from the history); camera.mp4 comes with :func:`camera_video`
    video: bool = False
    #: figures (plots, scene.mp4) also after a flight that did not exit 0 (``hitl``); ``fly`` skips them
    #: then: a lost link must end the process quickly
    figures_after_failure: bool = True
    #: keys added to every in-progress metrics.json (``hitl``: the scenario)
    progress_metrics: Mapping[str, Any] | None = None


async def open_companion_link(url: str, *, tlog_path: Path | None, **kwargs):
    """The companion's MAVLink link to the vehicle at ``url`` (``transport.open_link``), as the companion's
    system and component, every message read (no queue), logged to ``tlog_path``."""
    return await open_link(url, source_system=COMPANION_SYSTEM_ID, source_component=COMPANION_COMPONENT_ID,
                           tlog_path=tlog_path, queue_size=0, **kwargs)


def camera_video(report: FlightReport, camera):
    """``camera.mp4`` of the companion's camera view (``companion.vision.video.CameraVideo``; its ``add`` is the
    FlightConfig's ``camera_frame_hook``) when ``report`` asks for videos and logs, else None."""
    if not report.video or report.log_dir is None or camera is None:
        return None
    from companion.vision.video import CameraVideo
    return CameraVideo(report.log_dir / "camera.mp4", camera.sensor.rate_hz,
                       (camera.intrinsics.width_px, camera.intrinsics.height_px))


class FlightSigint:
    """SIGINT from a flight's start to the end of its report (:func:`sigint_handling`)."""

    def __init__(self, flight, name: str):
        self.flight, self.name = flight, name
        self._previous = None          # the caller's SIGINT handler while this one owns SIGINT, else None
        self._on_loop = False          # flight.interrupt is the event loop's SIGINT handler

    def install(self) -> None:
        """While the flight runs: ``flight.interrupt`` on the event loop (not in the main thread: nothing, the
        signal reaches the caller)."""
        previous = signal.getsignal(signal.SIGINT)
        try:
            asyncio.get_running_loop().add_signal_handler(signal.SIGINT, self.flight.interrupt)
        except (NotImplementedError, RuntimeError, ValueError):
            return
        self._previous, self._on_loop = previous, True

    def flight_over(self) -> None:
        """The flight returned: its outcome stands and its logs are written whatever the user presses now. A
        Python-level handler (it runs inside the report's synchronous writing too) says so, once per press."""
        if self._on_loop:
            asyncio.get_running_loop().remove_signal_handler(signal.SIGINT)
            self._on_loop = False
            signal.signal(signal.SIGINT, self._after_flight)

    def _after_flight(self, signum, frame) -> None:
        print(f"slungload {self.name}: Ctrl-C after the flight ended: its outcome stands, writing its logs first",
              file=sys.stderr, flush=True)

    def restore(self) -> None:
        """The caller's handler back (the block ended)."""
        if self._on_loop:
            asyncio.get_running_loop().remove_signal_handler(signal.SIGINT)
            self._on_loop = False
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


@contextlib.contextmanager
def sigint_handling(flight, name: str = "fly") -> Iterator[FlightSigint]:
    """While the flight runs, SIGINT is ``flight.interrupt`` (a first Ctrl-C stops shaped, a second holds at
    once and leaves OFFBOARD, exit 130); after :meth:`FlightSigint.flight_over` until the block ends (the
    links closed, the report written) a Ctrl-C is noted and cannot cut the logs or turn the flight's exit code
    into a crash. Outside the main thread the signal reaches the caller instead."""
    sigint = FlightSigint(flight, name)
    sigint.install()
    try:
        yield sigint
    finally:
        sigint.restore()


async def run_flight(vlink, schedule, config, clock, report: FlightReport, side: FlightSide,
                     video=None, name: str = "fly") -> tuple[Any, dict[str, Any]]:
    """Fly ``schedule`` with ``config`` on the started ``vlink``; returns (FlightResult, metrics).

    ``video``: the camera.mp4 writer of :func:`camera_video` (closed here). ``vlink`` is stopped and ``side``
    closed whatever happens; the report is written for every flight that returned, a Ctrl-C meanwhile only
    noted (:func:`sigint_handling`)."""
    try:
        flight = Flight(vlink, schedule, config, clock)
    except BaseException:
        await vlink.stop()
        await side.close()
        raise
    with sigint_handling(flight, name) as sigint:
        progress = None
        try:
            side.started(flight)
            if report.log_dir is not None:
                progress = asyncio.create_task(report_progress(
                    flight, report.log_dir, extra_metrics=dict(report.progress_metrics or {}) or None), name="progress")
            result = await flight.run()
        finally:
            sigint.flight_over()
            await cancel_and_reap(progress)
            await vlink.stop()
            await side.close()
        return result, write_report(result, report, side.metrics(result), video)


def write_report(result, report: FlightReport, extra_metrics: dict[str, Any] | None = None, video=None) -> dict:
    """The finished flight's metrics (``flight_report.flight_metrics`` plus ``extra_metrics``), written with
    history.csv, figures and flight.ulg to ``report.log_dir`` when there is one; closes ``video``."""
    figures = report.figures_after_failure or result.exit_code == 0
    if report.log_dir is not None:
        write_flight_logs(result, report.log_dir, vehicle=report.vehicle, plots=report.plots and figures,
                          scenario=report.scenario, maneuver_end_s=report.maneuver_end_s,
                          duration_s=report.duration_s, window_end_s=report.window_end_s,
                          extra_metrics=extra_metrics)
        metrics = result.metrics
    else:
        metrics = flight_metrics(result, report.vehicle, scenario=report.scenario,
                                 maneuver_end_s=report.maneuver_end_s, duration_s=report.duration_s,
                                 window_end_s=report.window_end_s)
        metrics.update(extra_metrics or {})
    if video is not None:
        video.close()
    # the judged exit code (flight_metrics: not stable, handed back moving) decides the scene video
    if report.video and report.log_dir is not None and (report.figures_after_failure or result.exit_code == 0):
        from companion.vision.video import write_scene_video
        vehicle = report.vehicle
        write_scene_video(result.history, report.log_dir / "scene.mp4", mount_m=vehicle.cables[0].quad_attachment_m,
                          arm_m=vehicle.arm_length_m)
    return metrics


def print_summary(metrics: Mapping[str, Any], stream=None) -> None:
    """The end-of-flight summary (``flight_safety.summary_lines``; its first line the reason, printed once)."""
    for line in summary_lines(metrics):
        print(line, file=stream if stream is not None else sys.stderr)


def command_exit_code(name: str, run: Callable[[], int], *, refused: tuple[type[BaseException], ...] = (),
                      say_interrupted: bool = True) -> int:
    """``run()``'s exit code; a Ctrl-C outside a flight (which maps its own to 130) is 130 too ("interrupted"
    with ``say_interrupted``), an error of ``refused`` is refused input: one line ``slungload NAME: ...``, 2."""
    try:
        return run()
    except KeyboardInterrupt:
        if say_interrupted:
            print("interrupted", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
    except refused as exc:
        print(f"slungload {name}: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
