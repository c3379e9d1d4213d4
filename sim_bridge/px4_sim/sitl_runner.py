"""Run a real PX4 SITL with ``slungload px4-sim`` as its simulator: instance, ports, processes, readiness.

One :class:`Px4SitlRun` is one PX4 instance ``N`` and its simulator, started together and stopped
together. ``slungload hitl --autopilot px4-sitl`` and the test suite's real-PX4 fixture
(``tests/support/px4_sitl.py``) both use it.

The launcher
    ``px4-sitl [-V VERSION] [-i N] [-p FILE.params] [-w DIR]`` (``../shared/px4-sitl/px4-sitl``:
    PX4-Autopilot v1.17 posix SITL in lockstep, and v1.13.3 with ``-V 1.13`` / ``-V 1.13-nolockstep``).
    :func:`find_launcher` takes an explicit path, else the environment variable ``SLUNGLOAD_PX4_SITL``
    (:data:`LAUNCHER_ENV`), else ``../shared/px4-sitl/px4-sitl`` beside the repository.

Instance and ports (PX4's ``init.d-posix/px4-rc.mavlink`` numbering)
    TCP ``4560+N`` (PX4 connects to the simulator), UDP ``14540+N`` (offboard API: PX4 sends there from
    ``14580+N``), ``18570+N`` (ground station link), ``14280+N`` -> ``14030+N`` (payload link),
    ``13030+N`` -> ``13280+N`` (gimbal). For ``N > 9`` PX4 sends every offboard link to 14549, so only
    ``N`` in 1..9 gives each instance its own offboard port (:data:`INSTANCES`; 0 is left to users who
    run PX4 by hand). An instance is claimed with an exclusive ``flock`` on
    ``/tmp/slungload-px4-sitl-N.lock`` (held until :meth:`Px4SitlRun.stop`) and only if all its ports
    are free, so parallel test workers, parallel suites and ``hitl`` never collide. The payload camera
    link gets a free UDP port from ``20000 + 100 N`` up (outside PX4's ranges).

Readiness
    v1.17: PX4's console prints "Ready for takeoff!" (commander, once EKF2 and the pre-arm checks pass;
    before that arming is answered TEMPORARILY_REJECTED). v1.13 prints no such line:
    ``bin/px4-commander --instance N check`` is polled until it says "Preflight check: OK" and
    "Prearm check: OK" (right after boot it may still say "Arming denied! manual control lost").

Companion-paced lockstep
    px4-sim runs with ``--pace-companion`` (PX4 builds with lockstep; :attr:`Px4SitlRun.pace_companion`): a
    ``fly --clock vehicle --payload-link`` :attr:`Px4SitlRun.payload_link_url` reports each finished tick and
    px4-sim keeps physics and PX4 within 30 ms of vehicle time of it, so the companion keeps up on a loaded
    machine at ``--speed max``; without reports (MAVSDK, PX4's shell, before fly starts) nothing changes.

Scheduling
    Started by root, PX4 SITL runs 27 of its 30 threads under SCHED_FIFO (priorities up to 99), which in
    lockstep at ``--speed max`` preempt every other process of the machine. The runner starts the
    launcher without CAP_SYS_NICE (:func:`without_realtime_scheduling`): PX4 then runs ordinary threads,
    as it does for any user who is not root. The v1.13.3 builds keep them
    (:attr:`Px4SitlRun.realtime_threads`): without lockstep PX4 runs on the wall clock (a companion flying it
    in real time needs a real-time priority too, ``fly --realtime-priority``), and v1.13's lockstep build on
    ordinary threads ran at half real time.

Teardown
    SIGTERM to the launcher (it stops PX4 and cleans up), SIGINT to px4-sim, then SIGKILL to each
    process group that is still alive after a grace period. Every process runs in its own session,
    and gets SIGTERM from the kernel if the process that started it dies first (``PR_SET_PDEATHSIG``).

Outputs kept in the run's folder: ``vehicle.params`` (what PX4 was given), ``px4-console.log``
(PX4's stdout and stderr), ``px4-sim.log``, ``px4/`` (PX4's working directory, ULog under ``log/``).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from companion.errors import SlungloadError

#: retry period of a busy PX4 instance claim, the poll period of the waits, and the pause after
#: ``commander check`` before its answer is read as final
CLAIM_RETRY_S = 0.5
POLL_S = 0.05
CHECK_SETTLE_S = 0.2

#: environment variable naming the PX4 SITL launcher
LAUNCHER_ENV = "SLUNGLOAD_PX4_SITL"
#: the launcher shipped beside the repository (relative to the repository root)
DEFAULT_LAUNCHER = Path("..") / "shared" / "px4-sitl" / "px4-sitl"
#: PX4 versions the launcher knows (its ``-V``)
VERSIONS = ("1.17", "1.13", "1.13-nolockstep")
#: instances with a private offboard port (PX4 maps every N > 9 to 14549)
INSTANCES = range(1, 10)
#: lock file of instance N
LOCK_PATH = "/tmp/slungload-px4-sitl-{n}.lock"
#: PX4's console line when the pre-arm checks pass (v1.17)
READY_TEXT = "Ready for takeoff!"
#: v1.13's answer to ``commander check`` when the pre-arm checks pass
PREFLIGHT_OK_TEXT = "Preflight check: OK"
PREARM_OK_TEXT = "Prearm check: OK"

_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class Px4SitlError(SlungloadError, RuntimeError):
    """PX4 SITL or px4-sim did not start or did not become ready (the message carries their output)."""


def repo_root() -> Path:
    """The repository root (the folder holding ``sim_bridge``)."""
    return Path(__file__).resolve().parents[2]


def find_launcher(explicit: str | os.PathLike | None = None) -> Path | None:
    """The PX4 SITL launcher: ``explicit``, else ``$SLUNGLOAD_PX4_SITL``, else ``../shared/px4-sitl/px4-sitl``
    beside the repository; None when none is an executable file. An explicit or environment path that is
    not executable raises :class:`FileNotFoundError` (a user asked for it)."""
    for given, what in ((explicit, "launcher"), (os.environ.get(LAUNCHER_ENV) or None, f"${LAUNCHER_ENV}")):
        if given:
            p = Path(given).expanduser()
            if not (p.is_file() and os.access(p, os.X_OK)):
                raise FileNotFoundError(f"{what} {p}: not an executable file")
            return p.resolve()
    p = (repo_root() / DEFAULT_LAUNCHER).resolve()
    return p if p.is_file() and os.access(p, os.X_OK) else None


def instance_ports(n: int) -> dict[str, tuple[str, int]]:
    """The ports PX4 instance ``n`` uses: name -> (``tcp`` or ``udp``, port)."""
    return {"simulator": ("tcp", 4560 + n), "offboard_remote": ("udp", 14540 + n),
            "offboard_local": ("udp", 14580 + n), "gcs_local": ("udp", 18570 + n),
            "payload_local": ("udp", 14280 + n), "payload_remote": ("udp", 14030 + n),
            "gimbal_local": ("udp", 13030 + n), "gimbal_remote": ("udp", 13280 + n)}


def port_free(kind: str, port: int) -> bool:
    """True when nothing is bound to ``port`` (TCP listeners found with SO_REUSEADDR, as px4-sim binds)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM)
    try:
        if kind == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


@dataclass
class InstanceClaim:
    """An instance held for this process: its number, lock file descriptor and payload-link port."""

    instance: int
    payload_port: int
    lock_fd: int

    def release(self) -> None:
        if self.lock_fd >= 0:
            os.close(self.lock_fd)      # closing drops the flock
            self.lock_fd = -1


def claim_instance(instances=INSTANCES, timeout_s: float = 60.0) -> InstanceClaim:
    """Lock the first free instance (lock file free and all its ports free); waits up to ``timeout_s``
    for one to come free. :class:`Px4SitlError` when none does."""
    deadline = time.monotonic() + timeout_s
    busy: dict[int, str] = {}
    while True:
        for n in instances:
            fd = os.open(LOCK_PATH.format(n=n), os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                    raise
                busy[n] = "locked"
                continue
            taken = [f"{kind} {port}" for kind, port in instance_ports(n).values() if not port_free(kind, port)]
            payload = next((p for p in range(20000 + 100 * n, 20100 + 100 * n) if port_free("udp", p)), None)
            if taken or payload is None:
                os.close(fd)
                busy[n] = "ports in use: " + (", ".join(taken) or f"udp {20000 + 100 * n}..{20099 + 100 * n}")
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return InstanceClaim(n, payload, fd)
        if time.monotonic() > deadline:
            raise Px4SitlError("no free PX4 instance: " + "; ".join(f"{n}: {why}" for n, why in busy.items()))
        time.sleep(CLAIM_RETRY_S)


def _children(pid: int) -> list[int]:
    out = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out += [int(c) for c in fh.read().split()]
    except OSError:
        pass
    return out


def _px4_process_of(pid: int) -> tuple[int, Path] | None:
    """``(pid, executable)`` of the ``bin/px4`` process among the descendants of ``pid`` (the launcher)."""
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            exe = Path(os.readlink(f"/proc/{p}/exe"))
        except OSError:
            exe = None
        if exe is not None and exe.name == "px4" and exe.parent.name == "bin":
            return p, exe
        todo += _children(p)
    return None


def _px4_binary_of(pid: int) -> Path | None:
    """The ``bin/px4`` executable among the descendants of ``pid`` (the launcher), if it runs."""
    found = _px4_process_of(pid)
    return found[1] if found else None


def thread_policies(pid: int) -> dict[str, int]:
    """Scheduling policies of the threads of the ``bin/px4`` process under ``pid`` (the launcher), counted by
    name (``SCHED_OTHER``, ``SCHED_FIFO``, ...; ``/proc/PID/task/TID/stat`` field 41); empty if none runs."""
    names = {0: "SCHED_OTHER", 1: "SCHED_FIFO", 2: "SCHED_RR", 3: "SCHED_BATCH", 5: "SCHED_IDLE"}
    found, counts = _px4_process_of(pid), {}
    if found is None:
        return counts
    for task in Path(f"/proc/{found[0]}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        policy = int(stat[stat.rindex(")") + 2:].split()[38])     # field 41, after "pid (comm) "
        key = names.get(policy, str(policy))
        counts[key] = counts.get(key, 0) + 1
    return counts


#: PX4 console lines that say what PX4 decided (its modules' INFO lines for commander, navigator and
#: failsafe, every WARN and ERROR), as opposed to parameter listings and start-up chatter
_CONSOLE_EVENT = re.compile(r"^(WARN|ERROR|PANIC)|\[(commander|navigator|failsafe|mavlink)\]")


def _tail(path: Path, lines: int, keep: re.Pattern | None = None) -> str:
    """The last ``lines`` lines of ``path`` (those ``keep`` matches, when given), ANSI colours removed."""
    try:
        text = _ANSI.sub("", path.read_text(errors="replace"))
    except OSError:
        return f"({path} not written)"
    rows = [r for r in text.splitlines() if keep is None or keep.search(r)]
    return "\n".join(rows[-lines:])


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the process that started it dies (Linux ``PR_SET_PDEATHSIG``),
    so a killed test worker or ``hitl`` never leaves a PX4 or px4-sim running."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)      # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def without_realtime_scheduling(cmd: list[str]) -> list[str]:
    """``cmd`` run without CAP_SYS_NICE where this process has it (root): ``setpriv`` drops it from the
    bounding and inheritable sets, so PX4's SCHED_FIFO thread attributes fail with EPERM and its posix
    layer creates ordinary threads, as for a user who is not root. Unchanged where the process has no
    such capability or ``setpriv`` (util-linux) is missing."""
    import shutil
    setpriv = shutil.which("setpriv")
    if setpriv is None or not _has_cap_sys_nice():
        return list(cmd)
    return [setpriv, "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", "--", *map(str, cmd)]


def _has_cap_sys_nice() -> bool:
    """CAP_SYS_NICE (bit 23) in this process's effective set (``/proc/self/status`` CapEff)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("CapEff:"):
                return bool(int(line.split()[1], 16) >> 23 & 1)
    except (OSError, ValueError):
        pass
    return os.geteuid() == 0


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


@dataclass
class Px4SitlRun:
    """PX4 SITL instance ``N`` plus ``slungload px4-sim`` serving it (see the module docstring).

    Parameters
    ----------
    folder : where the run keeps its files (created)
    launcher : the ``px4-sitl`` launcher (default :func:`find_launcher`)
    version : ``1.17``, ``1.13`` or ``1.13-nolockstep`` (the launcher's ``-V``)
    vehicle : vehicle TOML for px4-sim and its parameter export (default: the shipped Pelican)
    params : extra PX4 parameters ``{NAME: value}`` (override the exported ones)
    px4_sim_args : extra ``slungload px4-sim`` arguments (e.g. ``("--no-noise",)``)
    speed : px4-sim ``--speed`` (``max``: as fast as PX4 answers, lockstep)
    pace_companion : px4-sim ``--pace-companion`` (default on for the lockstep versions): a companion that
        flies with ``--clock vehicle --payload-link`` :attr:`payload_link_url` paces physics and PX4 (it
        reports each finished tick); before it reports, and a second after it stops, px4-sim runs unpaced,
        so runs without a companion (MAVSDK, PX4's shell) are not affected
    realtime_threads : let PX4 run its threads under SCHED_FIFO (default: the v1.13.3 builds only. Without
        lockstep it runs on the wall clock and needs its threads on time, as on a flight controller; v1.13's
        lockstep build on ordinary threads ran at half real time, 111 s simulated in 225 s with the
        companion's ticks 250 ms apart at p99, measured). Started by root, PX4's posix
        layer gives its work queues, commander, mavlink and the simulator threads FIFO priorities up to 99
        (measured: 27 of 30 threads); in lockstep at ``--speed max`` they then preempt every other process
        of the machine, the companion included (a real-time ``fly`` or ``serve`` beside it stalled 0.6-1.0 s
        and exited 8). Off, the launcher runs without CAP_SYS_NICE (``setpriv``), PX4 falls back to
        ordinary threads as it does for any user who is not root, and the machine is shared fairly
    """

    folder: Path
    launcher: Path | None = None
    version: str = "1.17"
    vehicle: str | None = None
    params: dict = field(default_factory=dict)
    px4_sim_args: tuple = ()
    speed: str = "max"
    pace_companion: bool = True
    realtime_threads: bool | None = None

    def __post_init__(self):
        if self.version not in VERSIONS:
            raise ValueError(f"version {self.version!r}: expected one of {', '.join(VERSIONS)}")
        self.folder = Path(self.folder)
        if self.realtime_threads is None:
            self.realtime_threads = self.version.startswith("1.13")
        self.launcher = Path(self.launcher) if self.launcher else find_launcher()
        if self.launcher is None:
            raise Px4SitlError(f"no PX4 SITL launcher (set {LAUNCHER_ENV} or provide {DEFAULT_LAUNCHER})")
        self.claim: InstanceClaim | None = None
        self.px4: subprocess.Popen | None = None
        self.sim: subprocess.Popen | None = None
        self.tree: Path | None = None
        self.ready_wall_s = float("nan")

    # ------------------------------------------------------------------ where things are
    @property
    def instance(self) -> int:
        if self.claim is None:
            raise Px4SitlError("not started")
        return self.claim.instance

    @property
    def offboard_url(self) -> str:
        """Where ``fly``/MAVSDK listen for PX4's offboard link: ``udpin://0.0.0.0:14540+N``."""
        return f"udpin://0.0.0.0:{14540 + self.instance}"

    @property
    def mavsdk_url(self) -> str:
        """The same link in MAVSDK's spelling (``udpin://0.0.0.0:14540+N``)."""
        return f"udpin://0.0.0.0:{14540 + self.instance}"

    @property
    def payload_link_url(self) -> str:
        """Where the companion listens for px4-sim's payload camera: ``udpin://0.0.0.0:PORT``."""
        return f"udpin://0.0.0.0:{self.claim.payload_port}"

    @property
    def simulator_url(self) -> str:
        """px4-sim's ``--listen`` (TCP 4560+N)."""
        return f"tcpin://127.0.0.1:{4560 + self.instance}"

    @property
    def params_path(self) -> Path:
        return self.folder / "vehicle.params"

    @property
    def workdir(self) -> Path:
        """PX4's working directory (parameters, dataman, ULog under ``log/``)."""
        return self.folder / "px4"

    @property
    def console_path(self) -> Path:
        return self.folder / "px4-console.log"

    @property
    def truth_path(self) -> Path:
        """px4-sim's true state (``--truth-csv``: sim_bridge/px4_sim/truth.py), for evaluating flights."""
        return self.folder / "truth.csv"

    @property
    def px4_sim_log_path(self) -> Path:
        return self.folder / "px4-sim.log"

    def ulog_paths(self) -> list[Path]:
        """PX4's ULog files of this run (newest last)."""
        return sorted((self.workdir / "log").glob("*/*.ulg"))

    def console_text(self) -> str:
        """PX4's console output so far (ANSI colours removed)."""
        try:
            return _ANSI.sub("", self.console_path.read_text(errors="replace"))
        except OSError:
            return ""

    def px4_sim_text(self) -> str:
        try:
            return self.px4_sim_log_path.read_text(errors="replace")
        except OSError:
            return ""

    # ------------------------------------------------------------------ start / stop
    def start(self, timeout_s: float = 120.0) -> "Px4SitlRun":
        """Claim an instance, write the parameters, start px4-sim and PX4, wait until PX4 is ready."""
        from sim_bridge.px4_sim.params_file import export_parameters, format_qgc_params

        self.folder.mkdir(parents=True, exist_ok=True)
        self.workdir.mkdir(exist_ok=True)
        target_version = "1.13" if self.version.startswith("1.13") else "1.17"
        params = export_parameters(self.vehicle, target="sitl", px4_version=target_version)
        params = [p for p in params if p[0] not in self.params]
        for name, value in self.params.items():
            params.append((name, value, 6 if isinstance(value, int) else 9))
        self.params_path.write_text(format_qgc_params(sorted(params), source=self.vehicle or "the shipped Pelican"))
        self.claim = claim_instance(timeout_s=timeout_s)
        t0 = time.monotonic()
        try:
            sim_cmd = [sys.executable, "-m", "companion.cli", "px4-sim", "--speed", self.speed,
                       "--listen", f"tcpin://127.0.0.1:{4560 + self.instance}",
                       "--payload-link", f"udpout://127.0.0.1:{self.claim.payload_port}",
                       "--px4-version", target_version, "--truth-csv", str(self.truth_path), *self.px4_sim_args]
            if self.pace_companion and self.version != "1.13-nolockstep" and "--pace-companion" not in sim_cmd:
                sim_cmd.append("--pace-companion")
            if self.vehicle:
                sim_cmd += ["--vehicle", str(self.vehicle)]
            with open(self.px4_sim_log_path, "wb") as log:
                self.sim = subprocess.Popen(sim_cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            start_new_session=True, cwd=self.folder, preexec_fn=_die_with_parent)
            self._wait_for(lambda: "waiting for PX4" in self.px4_sim_text(), "px4-sim to listen", t0 + 30.0)
            px4_cmd = [str(self.launcher), "-V", self.version, "-i", str(self.instance),
                       "-p", str(self.params_path), "-w", str(self.workdir)]
            px4_cmd = without_realtime_scheduling(px4_cmd) if not self.realtime_threads else px4_cmd
            with open(self.console_path, "wb") as log:
                self.px4 = subprocess.Popen(px4_cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            start_new_session=True, cwd=self.folder, preexec_fn=_die_with_parent)
            self._wait_for(self._ready, "PX4 to be ready for takeoff", t0 + timeout_s)
            self.ready_wall_s = time.monotonic() - t0
        except BaseException:
            self.stop()
            raise
        return self

    def _ready(self) -> bool:
        if self.tree is None:
            exe = _px4_binary_of(self.px4.pid)
            if exe is not None:
                self.tree = exe.parent.parent
        if self.version == "1.17":
            return READY_TEXT in self.console_text()
        if self.tree is None or "Startup script returned successfully" not in self.console_text():
            return False
        r = self.shell("commander", "check", timeout_s=10.0)
        time.sleep(CHECK_SETTLE_S)
        return PREFLIGHT_OK_TEXT in r.stdout and PREARM_OK_TEXT in r.stdout

    def _wait_for(self, predicate, what: str, deadline: float) -> None:
        while True:
            for name, proc in (("px4-sim", self.sim), ("PX4", self.px4)):
                if proc is not None and proc.poll() is not None:
                    raise Px4SitlError(f"{name} exited with {proc.returncode} while waiting for {what}\n"
                                       + self.failure_report())
            if predicate():
                return
            if time.monotonic() > deadline:
                raise Px4SitlError(f"timed out waiting for {what}\n" + self.failure_report())
            time.sleep(POLL_S)

    def alive(self) -> bool:
        return all(p is not None and p.poll() is None for p in (self.px4, self.sim))

    def stop(self, grace_s: float = 5.0) -> None:
        """Stop PX4 (SIGTERM to its launcher) and px4-sim (SIGINT), SIGKILL their groups after ``grace_s``."""
        for proc, sig in ((self.px4, signal.SIGTERM), (self.sim, signal.SIGINT)):
            if proc is not None and proc.poll() is None:
                try:
                    proc.send_signal(sig)
                except ProcessLookupError:
                    pass
        for proc in (self.px4, self.sim):
            if proc is None:
                continue
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                pass
            _signal_group(proc, signal.SIGKILL)     # anything left in the group (PX4 if the launcher died)
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                pass
        if self.claim is not None:
            self.claim.release()

    @contextlib.contextmanager
    def paused(self):
        """PX4 and px4-sim stopped (SIGSTOP to both process groups) for the block, then continued.

        In lockstep at ``--speed max`` the pair steps physics as fast as PX4 answers, vehicle idle or not:
        about 0.75 of a core while a test does something else (the differential suite's ``serve`` half:
        PX4 landed and disarmed). Stopped, neither runs and PX4's clock does not move: in lockstep nothing
        tells the pause from an instant. Refused for the build without lockstep (its clock is the wall's).
        """
        if self.version == "1.13-nolockstep":
            raise Px4SitlError("paused(): PX4 without lockstep runs on the wall clock; it cannot be paused")
        procs = [p for p in (self.sim, self.px4) if p is not None and p.poll() is None]
        for proc in procs:                  # the simulator first: PX4 then has nothing left to answer
            _signal_group(proc, signal.SIGSTOP)
        try:
            yield self
        finally:
            for proc in reversed(procs):    # PX4 first, so px4-sim's next sample finds it running
                _signal_group(proc, signal.SIGCONT)

    def run_companion(self, cmd: list[str], *, timeout_s: float | None = None, capture: bool = False,
                      start_timeout_s: float = 60.0) -> subprocess.CompletedProcess:
        """Run the companion command ``cmd`` (``slungload fly``) to its end, PX4 and px4-sim stopped
        (:meth:`paused`) from its start until its first line on stderr (fly's banner, printed once its flight
        is built and it is about to talk to the vehicle; or its error), so PX4 spends no vehicle time idling
        on the ground while the companion starts.

        At ``--speed max`` the pair runs 5-30x real time while nobody paces it: the wall seconds a companion
        takes to start on a busy machine became 20-110 s of vehicle time on the ground, over which EKF2's
        horizontal accelerometer-bias estimate wandered to its limit (EKF2_ABL_LIM, 0.4 m/s^2; seen once:
        3.5 deg of attitude error, 0.38 m XY error at attitude level). Once fly talks to the vehicle its
        progress reports pace px4-sim. Without lockstep the command just runs. ``capture``: stdout and
        stderr returned as text; otherwise they pass through (stderr line by line)."""
        hold = self.version != "1.13-nolockstep" and self.alive()
        started = threading.Event()
        err_lines: list[str] = []

        def read_stderr(stream) -> None:
            for line in stream:
                started.set()
                if capture:
                    err_lines.append(line)
                else:
                    sys.stderr.write(line)
                    sys.stderr.flush()
            started.set()

        with (self.paused() if hold else contextlib.nullcontext()):
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                    stdout=subprocess.PIPE if capture else None)
            reader = threading.Thread(target=read_stderr, args=(proc.stderr,), daemon=True)
            reader.start()
            started.wait(start_timeout_s if hold else 0.0)
        out_parts: list[str] = []
        out_reader = None
        if capture:
            out_reader = threading.Thread(target=lambda: out_parts.append(proc.stdout.read()), daemon=True)
            out_reader.start()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise
        finally:
            for thread in (reader, out_reader):
                if thread is not None:
                    thread.join(5.0)
        return subprocess.CompletedProcess(cmd, proc.returncode, "".join(out_parts) if capture else None,
                                           "".join(err_lines) if capture else None)

    def __enter__(self) -> "Px4SitlRun":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ PX4's shell
    def shell(self, command: str, *args: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess:
        """Run PX4's shell command ``bin/px4-COMMAND --instance N ARGS...`` of the unpacked tree
        (e.g. ``shell("listener", "vehicle_status", "-n", "1")``, ``shell("param", "show", "MPC_XY_VEL_MAX")``)."""
        if self.tree is None:
            exe = _px4_binary_of(self.px4.pid) if self.px4 is not None else None
            if exe is None:
                raise Px4SitlError("PX4 is not running")
            self.tree = exe.parent.parent
        cmd = [str(self.tree / "bin" / f"px4-{command}"), "--instance", str(self.instance), *args]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=self.workdir)
        r.stdout = _ANSI.sub("", r.stdout)
        return r

    def param(self, name: str) -> str | None:
        """PX4's value of parameter ``name`` as its ``param show`` prints it, or None when PX4 has no such parameter."""
        out = self.shell("param", "show", name).stdout
        m = re.search(rf"^[x+* ]*{re.escape(name)} \[[^\]]*\] : (\S+)", out, re.MULTILINE)
        return m.group(1) if m else None

    # ------------------------------------------------------------------ reports
    def failure_report(self, lines: int = 40) -> str:
        """Where the ULog is, px4-sim's log tail, then PX4's console events (commander, navigator, failsafe,
        warnings, errors): for a failure message. The events come last because a truncated report (CI keeps
        the end) must still say what PX4 decided."""
        inst = self.claim.instance if self.claim is not None else "?"
        ulogs = ", ".join(str(p) for p in self.ulog_paths()) or f"none under {self.workdir / 'log'}"
        return (f"PX4 SITL {self.version} instance {inst} (launcher {self.launcher}, folder {self.folder})\n"
                f"ULog: {ulogs}\n"
                f"--- px4-sim log ({self.px4_sim_log_path}), last {lines // 4} lines ---\n"
                f"{_tail(self.px4_sim_log_path, lines // 4)}\n"
                f"--- PX4 console events ({self.console_path}), last {lines} ---\n"
                f"{_tail(self.console_path, lines, _CONSOLE_EVENT)}")
