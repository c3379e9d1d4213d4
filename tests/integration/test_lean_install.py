"""A companion computer that only flies installs no sweep engine.

pyproject.toml keeps dask, distributed, pyarrow and bokeh in the ``[sweep]`` extra; ``fly``, ``check``,
``calibrate`` and ``hitl`` must run without them, and ``sweep`` must say in one line which extra it needs.
The processes below run with an import blocker in front of ``sys.meta_path``, so an import of any of those
packages fails exactly as it would on a machine where they were never installed.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SWEEP_ONLY = ("dask", "distributed", "pyarrow", "bokeh")

_BLOCKER = """
import sys
class _NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, _NotInstalled())
for m in list(sys.modules):
    if m.split('.')[0] in {blocked!r}:
        del sys.modules[m]
from companion.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _slungload_without_sweep(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    code = _BLOCKER.format(blocked=set(SWEEP_ONLY))
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_sweep_packages_are_an_extra_not_a_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    base = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in project["dependencies"]}
    assert not base & set(SWEEP_ONLY), base & set(SWEEP_ONLY)
    extra = {d.split(">")[0].strip().lower() for d in project["optional-dependencies"]["sweep"]}
    assert set(SWEEP_ONLY) <= extra
    assert any(d.startswith("slungload[sweep]") for d in project["optional-dependencies"]["test"])


def test_fly_help_and_a_hitl_flight_run_without_the_sweep_packages(tmp_path):
    r = _slungload_without_sweep("fly", "--help", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "--connect" in r.stdout
    out = tmp_path / "hitl"
    schedule = tmp_path / "short.toml"
    schedule.write_text('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 3.0\n'
                        'position_m = [1.0, 0.0, 0.0]\n')
    r = _slungload_without_sweep("hitl", str(schedule), "--out", str(out), "--quiet", "--no-plots", "--no-compare",
                                 cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["exit_code"] == 0


def test_sweep_without_its_extra_names_the_extra_in_one_line(tmp_path):
    r = _slungload_without_sweep("sweep", "table3_3", "--out", str(tmp_path / "sw"), cwd=tmp_path)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "slungload[sweep]" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "sw").exists()
