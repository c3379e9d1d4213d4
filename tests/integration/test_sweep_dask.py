"""``slungload sweep`` on Dask: an 8-case sweep on an embedded LocalCluster with 2 workers, and the same
spec on a real ``dask scheduler`` with two ``dask worker`` processes on loopback started here.

The spec mixes Controllers A and C, two cable lengths and a correct and a 3x wrong T_d. At l0 = 1 m
a 3x T_d makes the 2EI shaper (1.5 T_d = 9.3 s) longer than sim2's 7 s maneuver, which the scheduler
refuses: those two cases must be recorded as errors without stopping the sweep (and the exit is 1).
Durations are 1 s so the whole module runs in seconds.
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from companion.cli import main
from sim_bridge.sweep.run import metric_keys, run_case
from sim_bridge.sweep.spec import load_spec

SPEC = """\
name = "dask-8"
base = "sim2"
duration_s = 1.0
[grid]
controller = ["A", "C"]
cable_length_m = [0.5, 1.0]
td_error_factor = [1.0, 3.0]
"""


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "dask8.toml"
    p.write_text(SPEC)
    return p


def _rows(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


@pytest.fixture(scope="module")
def local_run(spec_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "res"
    import io
    from contextlib import redirect_stderr
    err = io.StringIO()
    with redirect_stderr(err):
        code = main(["sweep", str(spec_path), "--out", str(out), "--workers", "2", "--dashboard-address",
                     "127.0.0.1:0"])
    return code, err.getvalue(), out


def _check_results(out: Path, spec_path: Path) -> list[dict]:
    spec = load_spec(spec_path)
    rows = _rows(out)
    assert len(rows) == 8
    assert sorted(r["case_id"] for r in rows) == sorted(c.case_id for c in spec.cases())
    cols = set(rows[0])
    assert {"case_id", "status", "message", "controller", "cable_length_m", "td_error_factor"} <= cols
    assert set(metric_keys()) <= cols                           # every metrics.json key
    errors = [r for r in rows if r["status"] == "error"]
    assert sorted((r["controller"], r["cable_length_m"], r["td_error_factor"]) for r in errors) == [
        ("A", 1.0, 3.0), ("C", 1.0, 3.0)]
    assert all("must exceed the 2ei shaper duration" in r["message"] for r in errors)
    ran = [r for r in rows if r["status"] != "error"]
    assert all(r["status"] in ("ok", "unstable", "unjudged") and r["sim_time_s"] == pytest.approx(1.0) for r in ran)
    assert all((r["status"] == "ok") == (r["stable"] is True) for r in ran)
    # a run not judged (stable null) is neither ok nor unstable
    assert all((r["status"] == "unjudged") == (r["stable"] is None) for r in ran)
    # l0 = 0.5 m with a 3x T_d: the shaper fits but leaves a short unshaped part; the warning is recorded
    agg = [r for r in ran if r["td_error_factor"] == 3.0]
    assert agg and all("AggressivePlanWarning" in r["warnings"] for r in agg)
    import csv
    with open(out / "results.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [r["case_id"] for r in csv_rows] == [r["case_id"] for r in rows]
    assert (out / "report.md").is_file()
    assert (out / "report_heatmap_controller_cable_length_m.png").stat().st_size > 1000
    return rows


def test_local_cluster_two_workers(local_run, spec_path):
    code, err, out = local_run
    assert code == 1, err                                     # two cases raised (recorded, sweep finished)
    assert "embedded LocalCluster" in err and "2 workers" in err
    assert "dashboard: http://127.0.0.1:" in err
    assert "8/8 done" in err and "2 errors" in err
    rows = _check_results(out, spec_path)
    # every case is a pure function of its parameters: re-running one in this process gives the same metrics
    spec = load_spec(spec_path)
    case = next(c for c in spec.cases() if c.params["controller"] == "C" and c.params["td_error_factor"] == 3.0
                and c.params["cable_length_m"] == 0.5)
    again = run_case(spec.base_scenario, case.params)
    row = next(r for r in rows if r["case_id"] == case.case_id)
    for k in metric_keys():
        if k != "wall_time_s":
            assert again[k] == row[k], k


def _dask_cli() -> str:
    exe = Path(sys.executable).parent / "dask"
    assert exe.exists(), "the dask command (package 'dask', a runtime dependency) is not installed"
    return str(exe)


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


def test_real_scheduler_and_two_workers(local_run, spec_path, tmp_path, capsys):
    """The same spec on `dask scheduler` + 2 `dask worker` processes (loopback, port 0, scheduler file):
    identical metrics case by case, both workers used."""
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ)
    procs = []
    try:
        procs.append(subprocess.Popen([_dask_cli(), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        t_end = time.monotonic() + 60
        while not (sched_file.exists() and sched_file.stat().st_size > 0):
            assert procs[0].poll() is None, "dask scheduler exited"
            assert time.monotonic() < t_end, "dask scheduler did not write its scheduler file"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(subprocess.Popen([_dask_cli(), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}",
                                           "--memory-limit", "2GiB"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        from distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
            worker_pids = set(c.run(os.getpid).values())
        out = tmp_path / "res"
        code = main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address])
        err = capsys.readouterr().err
        assert code == 1, err
        assert f"scheduler {address}" in err and "2 workers" in err
        rows = _check_results(out, spec_path)
    finally:
        _stop(procs[1:])
        _stop(procs[:1])
    used = {int(r["worker"].rsplit(":", 1)[1]) for r in rows if r["worker"]}
    assert used == worker_pids                                  # both dask worker processes ran cases
    local = {r["case_id"]: r for r in _rows(local_run[2])}
    for r in rows:
        for k in metric_keys():
            if k != "wall_time_s":
                assert r[k] == local[r["case_id"]][k], (k, r["case_id"])
        assert r["status"] == local[r["case_id"]]["status"]


def test_dashboard_none_takes_no_fixed_port():
    """``--dashboard-address none``: distributed's scheduler still serves its HTTP routes (health,
    metrics), on 8787 unless told otherwise; ours go to a free port, so a second sweep, a Jupyter
    dashboard or a parallel test on 8787 neither collides nor draws "Port 8787 is already in use"."""
    import socket
    import warnings

    from sim_bridge.sweep.run import open_client

    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))          # taken by us, or already by someone else: either way taken
        holder.listen()
    except OSError:
        pass
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("error", message="Port 8787")
            with open_client(workers=1, dashboard_address=None, log=lambda _: None) as client:
                port = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.http_server.port)
    finally:
        holder.close()
    assert port != 8787 and port > 0
