"""``slungload sweep --resume`` after a sweep killed midway (SIGKILL of its whole process group):
no finished case is run again, none is lost, and a directory holding a sweep is not overwritten."""
import json
import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq

from companion.cli import main
from sim_bridge.sweep.spec import load_spec

SPEC = """\
name = "resume-16"
base = "sim1"
duration_s = 6.0
[grid]
controller = ["A", "C"]
cable_length_m = [0.6, 0.8, 1.0, 1.4]
[random]
samples = 2
seed = 3
noise_seed = { dist = "randint", low = 0, high = 100000 }
"""


def _journal_rows(path):
    rows = []
    if path.exists():
        for line in path.read_text().split("\n"):
            try:
                rows.append(json.loads(line))
            except ValueError:
                pass                              # empty, or the line the kill cut short
    return rows


def test_killed_sweep_resumes_without_rerunning_or_losing_cases(tmp_path, capsys):
    spec_path = tmp_path / "resume.toml"
    spec_path.write_text(SPEC)
    spec = load_spec(spec_path)
    out = tmp_path / "res"
    journal = out / "cases.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "sweep", str(spec_path), "--out", str(out),
                             "--workers", "2", "--dashboard-address", "none"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        t_end = time.monotonic() + 120
        while len(_journal_rows(journal)) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < t_end, "no case finished within 120 s"
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)           # the sweep, its cluster and its workers (own session)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        proc.stderr.close()
    before = {r["case_id"]: r for r in _journal_rows(journal)}
    assert 3 <= len(before) < spec.n_cases, "the kill came too late to test resuming"
    # the Parquet file is always whole (rewritten atomically), holding finished cases only
    killed_table = pq.read_table(out / "results.parquet").to_pylist()
    assert {r["case_id"] for r in killed_table} <= set(before)

    # the directory holds a sweep: not overwritten without --resume
    assert main(["sweep", str(spec_path), "--out", str(out), "--workers", "2"]) == 2
    assert "pass --resume" in capsys.readouterr().err

    assert main(["sweep", str(spec_path), "--out", str(out), "--workers", "2", "--resume",
                 "--dashboard-address", "none"]) == 0
    err = capsys.readouterr().err
    assert f"resume: {len(before)} of {spec.n_cases} cases already recorded, " \
           f"{spec.n_cases - len(before)} to run" in err
    after = _journal_rows(journal)
    ids = [r["case_id"] for r in after]
    assert len(ids) == len(set(ids)) == spec.n_cases                   # each case recorded exactly once
    assert set(ids) == {c.case_id for c in spec.cases()}               # none lost
    by_id = {r["case_id"]: r for r in after}
    for cid, r in before.items():                                      # finished cases were not run again
        assert by_id[cid] == r
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["case_id"] for r in table] == [c.case_id for c in spec.cases()]   # final files in case order
    assert all(r["status"] in ("ok", "unstable") for r in table)

    # resuming a finished sweep runs nothing and still exits 0
    assert main(["sweep", str(spec_path), "--out", str(out), "--resume"]) == 0
    assert f"resume: {spec.n_cases} of {spec.n_cases} cases already recorded, 0 to run" in capsys.readouterr().err
    assert len(_journal_rows(journal)) == spec.n_cases


def test_resume_refuses_another_sweeps_directory(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    (out / "cases.jsonl").write_text("")
    (out / "sweep.json").write_text(json.dumps({"name": "something-else"}))
    assert main(["sweep", "table3_3", "--out", str(out), "--resume"]) == 2
    assert "holds sweep 'something-else', not 'table3.3'" in capsys.readouterr().err
