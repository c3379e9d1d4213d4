"""``python -m tools.check_docs [--all]``: run every command README.md and docs/*.md show, as written.

Commands are the lines of fenced ``bash`` blocks and the inline ```slungload ...``` spans. Each
is run in a fresh copy of the source tree (the shipped sample files included, nothing else) with
``bash -c`` and its exit code checked. Every extracted command gets one treatment, and a command
the tables below do not know is an error (so a new doc command is never skipped silently):

* ``run``: run as written, within a time limit (the default treatment of a concrete command);
* ``bounded``: a command that runs until stopped (``serve``): started, must print its first
  status line (its loop runs), is then stopped with SIGINT, and must exit 0;
* ``long``: run as written, but only with ``--all`` (minutes: full sweeps, benchmarks, the other
  hitl targets); ``tests/integration/test_docs_commands.py`` runs the rest;
* ``help``: a synopsis (placeholders such as ``DIR``, ``[--opt]``, ``a|b``, ``...``) or a bare
  command name in prose: ``slungload COMMAND --help`` must exit 0;
* ``skip``: needs what this machine does not have (a PX4 build, a serial port), with the reason.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Longest wait for a ``bounded`` command's first status line (``t= ...``: it runs) [s].
READY_TIMEOUT_S = 60.0

#: Concrete commands that are not run in the suite, with the reason (exact text after extraction).
SKIP = {
    "slungload px4-sim --speed max --listen tcpin://0.0.0.0:4561 --payload-link udpout://127.0.0.1:20100 "
    "--pace-companion":
        "waits for PX4 SITL instance 1; the real-PX4 tests run this pair on a free instance (tests/support/px4_sitl.py)",
    "slungload hitl sim2 --autopilot px4-sitl --output attitude":
        "documented as exiting 5 (the u-turn from a 2.5 m hover fails the pre-flight check); "
        "tests/interop/test_real_px4_fly.py flies Sim 2 from a hover schedule instead",
    "slungload fly companion/data/example_schedule.toml --connect udpin://0.0.0.0:14541 "
    "--payload-link udpin://0.0.0.0:20100 --output setpoint --arm --land --clock vehicle":
        "flies PX4 SITL instance 1 started by hand; tests/interop/test_real_px4_fly.py flies it through the fixture",
    "slungload hitl companion/data/example_schedule.toml --autopilot px4-sitl=/opt/px4/px4-sitl --output attitude":
        "an example launcher path; tests/interop/test_real_px4_hitl.py flies this with the shared launcher",
    "slungload px4-sim --serial /dev/ttyACM0:921600": "needs a PX4 board on a serial port (HITL)",
    "slungload px4-sim --tlog sim.tlog": "waits for PX4 SITL to connect on TCP 4560; needs a PX4 build",
    "python -m pip install -e . && slungload hitl": "installs the package (done by the test setup); "
                                                    "`slungload hitl` alone is run (~8 s)",
    'python -m pip install -e ".[test]" && python -m pytest -q': "the test suite itself (recursive)",
    "slungload reproduce ch2 --out results/ch2":
        "tests/integration/test_reproduce_ch2.py runs this command (--out in a temporary folder) and checks every figure "
        "and number it writes; run here too it cost the suite ~30 s a second time",
}
#: Commands run only with ``--all`` (minutes each).
LONG = {
    "slungload hitl sim3 --controller C --output actuator --out runs/sim3 --speed max": "Sim 3 end to end, ~1 min",
    "slungload sim sim5 --controller C,D,E --out out/": "three MPC runs of Sim 5, ~1 min",
    "slungload reproduce ch4 --out out/ch4": "Sims 4-6 and the ch. 4 studies, minutes",
    "slungload sweep table3_3 --out results/table3_3": "the whole Table 3.3 sweep",
    "slungload reproduce ch4": "Sims 4-6 and the ch. 4 studies, minutes",
    "slungload hitl --payload-source image": "Sim 2 flown on the rendered camera over MJPEG, minutes",
    "slungload bench --only camera": "benchmark", "slungload bench --only jitter": "benchmark",
    "slungload bench --only controller": "benchmark", "slungload bench --only mpc": "benchmark",
    "slungload bench --only plant": "benchmark", "slungload bench --only flood": "benchmark",
    "slungload bench --only trajectory": "benchmark", "slungload bench --only vehicle": "benchmark",
    "slungload bench --only sweep": "benchmark",
    "slungload fly companion/data/example_schedule.toml --output setpoint --arm --land":
        "the documented serve + fly flight in real time, ~50 s (tests/integration/test_serve_fly_documented.py flies it in lockstep)",
    "slungload hitl companion/data/example_schedule.toml --autopilot px4-sitl --output setpoint":
        "a real PX4 SITL flight, ~45 s (tests/interop/test_real_px4_hitl.py flies it at attitude level)",
    "slungload soak --vehicle-hours 1": "one vehicle-hour of lockstep hitl, ~16 min (tests/integration/test_soak.py runs 45 s of it)",
}
#: Names in prose that are not meant to run as written: their --help is checked.
MENTIONS = {"slungload calibrate camera", "slungload reproduce ch2"}
#: Commands that run until stopped.
BOUNDED = {
    "slungload serve --connect udpout://127.0.0.1:14551 --no-gcs",
}
#: Every command run (or checked with --help) gets this much time [s].
TIMEOUT_S = {"run": 120.0, "help": 30.0, "long": 1800.0}

#: a placeholder: [--opt], a|b, ..., an upper-case word (DIR, SCHEDULER_HOST, FILE.csv) or X, N, R, S, F
_PLACEHOLDER = re.compile(r"\[|\||\.\.\.|\b[A-Z][A-Z0-9_]*[A-Z]\b|\b[XNRSF]\b")


@dataclass(frozen=True)
class DocCommand:
    source: str          # "README.md" or "docs/x.md"
    text: str            # the command, as written (continuation lines joined)
    kind: str            # run | bounded | long | help | skip
    reason: str = ""
    background: str | None = None    # started before, stopped with SIGINT after (``CMD &`` in the block)

    @property
    def bash(self) -> str:
        if self.kind == "help":           # the command words before the first placeholder or option
            words = []
            for w in self.text.split()[1:]:
                if w.startswith("-") or _PLACEHOLDER.search(w) or w == "COMMAND":
                    break
                words.append(w)
            return " ".join(["slungload", *words, "--help"])
        return self.text


def _strip_comment(line: str) -> str:
    return re.sub(r"\s+#\s.*$", "", line).strip()


def _is_message(line: str) -> bool:
    """``slungload calibrate propeller: error: ...``: a quoted message, not a command."""
    return any(w.endswith(":") for w in line.split()[:3])


def _fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block."""
    blocks, lang, body = [], None, []
    for line in text.splitlines():
        fence = re.match(r"\s*(?:\d+\.\s+)?```(\S*)\s*$", line)       # also "2. ```bash" in a list
        if fence:
            if lang is None:
                lang, body = fence.group(1), []
            else:
                blocks.append((lang, "\n".join(body) + "\n"))
                lang = None
        elif lang is not None:
            body.append(line.strip() if line.startswith("   ") else line)
    return blocks


def extract(root: Path = REPO) -> list[tuple[str, str, str | None, bool]]:
    """(source file, command, background command, in a code block) of every command the docs show.

    Every line of a fenced ``bash``/``sh`` block; the ``slungload``/``python -m`` lines of an
    unlabelled block; every inline ``slungload`` span. In a block, ``CMD &`` is the background
    (a vehicle) of the next command, and ``kill -INT %1`` after it stops it.
    """
    out = []
    for f in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        text = f.read_text(encoding="utf-8")
        rel = str(f.relative_to(root))
        for lang, body in _fenced_blocks(text):
            if lang not in ("bash", "sh", ""):
                continue
            block = re.sub(r"\\\n\s*", "", body)                # continuation lines
            background = None
            for line in block.splitlines():
                line = _strip_comment(line)
                if not line or line.startswith("#") or line == "kill -INT %1":
                    continue
                if not lang and (not line.startswith(("slungload ", "python ")) or _is_message(line)):
                    continue
                if line.endswith("&"):
                    background = line[:-1].strip()
                    continue
                out.append((rel, line, background, True))
                background = None
        for m in re.finditer(r"`(slungload [^`]+)`", text):
            if not _is_message(m.group(1)):
                out.append((rel, " ".join(m.group(1).split()), None, False))
    return out


def classify(source: str, text: str, background: str | None = None, in_block: bool = False) -> DocCommand:
    """The treatment of one command; a bare ``slungload CMD`` is run in a code block, --help'ed in prose."""
    if background is not None:
        return DocCommand(source, text, "long" if text in LONG else "run",
                          f"with `{background}` in the background", background)
    if text in SKIP:
        return DocCommand(source, text, "skip", SKIP[text])
    if text in LONG:
        return DocCommand(source, text, "long", LONG[text])
    if text in BOUNDED:
        return DocCommand(source, text, "bounded", "stopped with SIGINT after its first status line")
    words = text.split()
    if words[0] == "slungload" and ((len(words) == 2 and not in_block) or text in MENTIONS
                                    or _PLACEHOLDER.search(text)):
        return DocCommand(source, text, "help", "synopsis or command name: --help checked")
    if words[:2] == ["slungload", "serve"]:             # a simulated vehicle runs until stopped
        return DocCommand(source, text, "bounded", "stopped with SIGINT after its first status line")
    return DocCommand(source, text, "run")


def commands(root: Path = REPO) -> list[DocCommand]:
    """Every distinct documented command with its treatment (first source wins)."""
    seen, out = set(), []
    for source, text, background, in_block in extract(root):
        c = classify(source, text, background, in_block)
        if c.bash not in seen:
            seen.add(c.bash)
            out.append(c)
    return out


def fresh_tree(dest: Path) -> Path:
    """A copy of the source tree (no git, no earlier runs) to run the commands in."""
    shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(
        ".git", "runs", "results", "cal", "__pycache__", "*.egg-info", ".pytest_cache"))
    return dest


def _env() -> dict:
    bindir = str(Path(sys.executable).parent)                 # the venv's `slungload`
    return dict(os.environ, PATH=bindir + os.pathsep + os.environ.get("PATH", ""), MPLBACKEND="Agg",
                PYTHONUNBUFFERED="1")


def run_command(c: DocCommand, cwd: Path) -> tuple[bool, str]:
    """Run one command in ``cwd``; (passed, what happened)."""
    if c.background is not None:
        bg = subprocess.Popen(["bash", "-c", f"exec {c.background}"], cwd=cwd, env=_env(),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            time.sleep(1.0)
            if bg.poll() is not None:
                return False, f"background `{c.background}` exited {bg.returncode}\n{bg.communicate()[0]}"
            ok, what = run_command(DocCommand(c.source, c.text, c.kind), cwd)
        finally:
            if bg.poll() is None:
                bg.send_signal(signal.SIGINT)
            try:
                bg_out = bg.communicate(timeout=30.0)[0]
            except subprocess.TimeoutExpired:
                bg.kill()
                bg_out = bg.communicate()[0]
        if bg.returncode != 0:
            return False, f"background `{c.background}` exited {bg.returncode} after SIGINT\n{bg_out[-2000:]}"
        return ok, what
    if c.kind == "bounded":
        proc = subprocess.Popen(["bash", "-c", f"exec {c.bash}"], cwd=cwd, env=_env(),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        running = threading.Event()

        def read():
            for line in proc.stdout:
                lines.append(line)
                if line.startswith("t="):          # serve's first status line: its loop is running
                    running.set()
        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not running.is_set() and proc.poll() is None and time.monotonic() < deadline:
            running.wait(0.05)
        early = proc.poll()
        if early is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return False, "did not stop within 30 s of SIGINT\n" + "".join(lines)
        reader.join(5.0)
        out = "".join(lines)
        if early is not None or not running.is_set():
            return False, f"exit {proc.returncode} before its first status line\n{out[-2000:]}"
        return proc.returncode == 0, f"exit {proc.returncode} after SIGINT\n{out[-2000:]}"
    try:
        r = subprocess.run(["bash", "-c", c.bash], cwd=cwd, env=_env(), capture_output=True, text=True,
                           timeout=TIMEOUT_S.get(c.kind, 120.0))
    except subprocess.TimeoutExpired:
        return False, f"timed out after {TIMEOUT_S.get(c.kind, 120.0):g} s"
    return r.returncode == 0, f"exit {r.returncode}\n{(r.stdout + r.stderr)[-2000:]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--all", action="store_true", help="also run the long commands")
    args = ap.parse_args(argv)
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        cwd = fresh_tree(Path(tmp) / "slungload")
        for c in commands():
            if c.kind == "skip" or (c.kind == "long" and not args.all):
                print(f"SKIP  {c.text}  ({c.reason if c.kind == 'skip' else 'long: --all'}) [{c.source}]")
                continue
            t0 = time.monotonic()
            ok, what = run_command(c, cwd)
            failed += not ok
            print(f"{'ok   ' if ok else 'FAIL '} {c.bash}  [{c.source}, {time.monotonic() - t0:.1f} s]")
            if not ok:
                print("      " + what.replace("\n", "\n      "))
    print(f"{failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
