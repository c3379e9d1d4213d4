"""Sweep throughput on Dask: simulated seconds per wall second with 1 and 2 LocalCluster workers.

The same cases (sim1, 300 s, Controller C at 100 Hz, plant RK4 at 1 kHz, noise on, different noise
seeds) run through the sweep engine (``sim_bridge.sweep.run.execute``: one task per case, each result
journalled at once) on an embedded LocalCluster of 1 and of 2 single-threaded worker processes.
Each worker is warmed first (imports, numba cache, hover settling) so the figure is the steady
rate a long sweep sees. Also the scaling 2 vs 1 worker (goal >= 1.8x on an idle 2-core machine)
and the largest worker resident memory. Reported, never asserted.
"""
from __future__ import annotations

import tempfile
import time


def _warm():
    from sim_bridge.sim.scenario import Scenario, simulate
    simulate(Scenario.load("sim1").replace(duration_s=0.2), "C")
    return True


def _rss_mb():
    import psutil
    return psutil.Process().memory_info().rss / 2 ** 20


def _cpu_s():
    return time.process_time()


def _throughput(n_workers: int, n_cases: int, duration_s: float) -> tuple[float, float, float, float]:
    from sim_bridge.sweep.run import Progress, ResultStore, execute, open_client
    from sim_bridge.sweep.spec import parse_spec

    spec = parse_spec({"name": f"bench-{n_workers}", "base": "sim1", "duration_s": duration_s,
                       "grid": {"controller": "C", "noise_seed": list(range(1, n_cases + 1))}})
    cases = spec.cases()
    with tempfile.TemporaryDirectory() as d:
        store = ResultStore(d, spec, cases)
        store.open()
        with open_client(n_workers, dashboard_address=None, log=lambda s: None) as client:
            client.run(_warm)
            prog = Progress(total=len(cases))
            cpu0 = client.run(_cpu_s)
            t0 = time.perf_counter()
            lost = execute(client, spec, cases, store, prog, lambda line, final: None)
            wall = time.perf_counter() - t0
            cpu1 = client.run(_cpu_s)
            rss = max(client.run(_rss_mb).values())
        store.close()
    assert not lost and prog.counts["error"] == 0, prog.counts
    cpu = sum(cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0)
    return prog.sim_s / wall, wall, rss, prog.sim_s / max(cpu, 1e-9)


def _in_process(n_cases: int, duration_s: float) -> float:
    """The same cases one after another in this process, no Dask (the engine's overhead is the gap)."""
    from sim_bridge.sim.scenario import Scenario, simulate

    _warm()
    sc = Scenario.load("sim1").replace(duration_s=duration_s)
    t0 = time.perf_counter()
    sim = sum(simulate(sc, "C", seed=s).metrics["sim_time_s"] for s in range(1, n_cases + 1))
    return sim / (time.perf_counter() - t0)


def run(quick: bool = False) -> list[dict]:
    import os

    # cases of 300 s: with the compiled loop a 10 s case takes ~10-40 ms, where Dask's and the result
    # journal's few milliseconds per case would be measured instead of the simulation
    n_cases, dur = (4, 4.0) if quick else (32, 300.0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows = [{"name": "sweep cases in process, no Dask (sim1, C at 100 Hz)", "value": _in_process(n_cases, dur),
             "unit": "sim s / wall s", "note": f"{n_cases} cases of {dur:g} s; load average {load:.1f} at start"}]
    rates = {}
    for n in (1, 2):
        rate, wall, rss, per_cpu = _throughput(n, n_cases, dur)
        rates[n] = rate
        rows.append({"name": f"sweep throughput, {n} LocalCluster worker{'s' if n > 1 else ''} (sim1, C at 100 Hz)",
                     "value": rate, "unit": "sim s / wall s",
                     "note": f"{n_cases} cases of {dur:g} s in {wall:.2f} s; {per_cpu:.0f} sim s per worker CPU s; "
                             f"max worker RSS {rss:.0f} MiB"})
    rows.append({"name": "sweep scaling, 2 workers vs 1", "value": rates[2] / rates[1], "unit": "x",
                 "note": "goal >= 1.8x on an idle 2-core machine"})
    return rows
