"""Sweeps on Dask: run a spec's cases on a local or remote Dask cluster and record each one at once.

``slungload sweep`` (``sim_bridge/sweep/command.py``) parses a spec
(``sim_bridge/sweep/spec.py``), then :func:`run_sweep`:

1. opens the results directory (:class:`ResultStore`): ``cases.jsonl`` is the
   journal, one JSON object per finished case, appended and fsynced as soon as
   the case is back; ``results.csv`` is appended with it; ``results.parquet``
   (pyarrow) is rewritten atomically (temporary file + rename) within a second
   of each finished case (at most once a second), and at the end. ``--resume`` reads
   the journal (a line cut short by a kill is dropped) and skips every case whose
   id (a stable hash of its parameters) is in it, so a killed sweep loses only
   the cases that were running;
2. starts an embedded ``distributed.LocalCluster`` (one single-threaded worker
   process per core) or connects to ``--scheduler``; checks every worker can
   import this package;
3. submits one task per case (:func:`run_case`, a pure function of the base
   scenario and the case's parameters) and records results as they complete.
   A case that raises, or whose worker dies (``KilledWorker``), is recorded with
   ``status = "error"`` and its message; the sweep goes on;
4. prints progress (done/total, rate, ETA, failures) and writes the report
   (``sim_bridge/sweep/report.py``).

Row columns: ``case_id``, ``case_index``, ``draw``, every parameter, ``status``
(``ok`` / ``unstable`` / ``error``), ``message``, every ``metrics.json`` key
(``companion.metrics.compute_metrics``), ``warnings`` (the distinct warnings the case
raised, e.g. an aggressive shaped plan) and ``worker`` (host:pid).
"""
from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from sim_bridge.sweep.spec import AXES, MAX_CASES, Case, SweepSpec
from companion.errors import SlungloadError

#: how often the driver looks for finished cases when none is ready
RESULT_POLL_S = 0.05

JOURNAL = "cases.jsonl"
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
META = "sweep.json"
#: what a sweep writes besides its journal: in a folder without a journal these are someone else's
OUTPUT_FILES = (RESULTS_CSV, RESULTS_PARQUET, META, "report.md")
STATUSES = ("ok", "unstable", "unjudged", "timeout", "error")


class SweepError(SlungloadError):
    """A sweep that cannot start or continue; ``code`` is the exit code (2 bad input, 3 cluster)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


# -- one case (runs on a worker) -------------------------------------------------------------------
#: wall-time limit of one case [s]: checked at the simulation's progress reports (about 20 per case);
#: a case past it is stopped and recorded with status "timeout"
CASE_TIME_LIMIT_S = 900.0


class _CaseTimeLimit(Exception):
    pass


def run_case(base, params: Mapping[str, Any], time_limit_s: float = CASE_TIME_LIMIT_S) -> dict:
    """Simulate one case; never raises: ``{status, message, worker, **metrics}`` (status ``timeout`` for a
    case stopped at ``time_limit_s`` of wall time)."""
    import socket
    import warnings

    from sim_bridge.sim.scenario import simulate
    from sim_bridge.sweep.spec import case_inputs

    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.monotonic()

    def watch(fraction: float) -> None:
        if time.monotonic() - t0 > time_limit_s:
            raise _CaseTimeLimit(f"stopped at {100 * fraction:.0f} % after {time.monotonic() - t0:.0f} s "
                                 f"(the per-case limit is {time_limit_s:g} s)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            sc, controller, kw = case_inputs(base, params)
            res = simulate(sc, controller, progress=watch, **kw)
        except _CaseTimeLimit as exc:
            return {"status": "timeout", "message": str(exc), "worker": worker, "warnings": _warning_text(caught)}
        except Exception as exc:       # recorded as the case's result, never swallowed
            return {"status": "error", "message": f"{type(exc).__name__}: {exc}", "worker": worker,
                    "warnings": _warning_text(caught)}
    m = res.metrics
    if m["stable"]:
        status, msg = "ok", ""
    elif m["stable"] is None:       # too short to judge (companion.metrics): neither ok nor unstable
        status = "unjudged"
        msg = res.error or "not judged: too short after the last maneuver to judge the swing (companion.metrics)"
    else:
        status = "unstable"
        msg = res.error or ("not stable: diverged, flipped or motors saturated through the last second "
                            "(companion.metrics)")
    return {"status": status, "message": msg, "worker": worker, "warnings": _warning_text(caught), **m}


def _warning_text(caught) -> str:
    """The distinct warnings a case raised (e.g. an aggressive shaped plan), '; '-joined."""
    msgs = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    return "; ".join(msgs)


def _sample_metrics() -> dict:
    """``compute_metrics`` of a two-row history: the metrics.json keys, in order, with their types."""
    import numpy as np

    from companion.metrics import compute_metrics

    h = {"t_s": np.array([0.0, 1.0]), "swing_angle_deg": np.zeros(2), "quad_x_m": np.zeros(2),
         "quad_y_m": np.zeros(2)}
    return compute_metrics(h, controller="C", scenario="s")


def metric_keys() -> list[str]:
    """The keys of ``metrics.json`` (``companion.metrics.compute_metrics``), in its order."""
    return list(_sample_metrics())


def columns(spec: SweepSpec) -> list[str]:
    cols = ["case_id", "case_index", "draw", *spec.axes, "status", "message"]
    cols += [k for k in metric_keys() if k not in cols]
    return cols + ["warnings", "worker"]


def _arrow_schema(spec: SweepSpec, cols: list[str]):
    import pyarrow as pa

    sample = _sample_metrics()
    kinds = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "choice": pa.string()}
    fields = []
    for c in cols:
        if c in ("case_index", "draw"):
            t = pa.int64()
        elif c in AXES:
            t = kinds[AXES[c].kind]
        elif c in sample:
            v = sample[c]
            t = pa.bool_() if isinstance(v, bool) else pa.string() if isinstance(v, str) else pa.float64()
        else:
            t = pa.string()
        fields.append(pa.field(c, t))
    return pa.schema(fields)


# -- the results directory ---------------------------------------------------------------------------
class ResultStore:
    """``DIR/cases.jsonl`` (journal), ``results.csv`` and ``results.parquet`` of one sweep (module doc)."""

    def __init__(self, out_dir: str | Path, spec: SweepSpec, cases: list[Case], resume: bool = False,
                 parquet_interval_s: float = 1.0):
        self.dir = Path(out_dir)
        self.spec = spec
        self.cols = columns(spec)
        self.schema = _arrow_schema(spec, self.cols)
        self.ids = {c.case_id for c in cases}
        self.rows: dict[str, dict] = {}
        self.foreign = 0
        self.dropped_partial = 0
        self.parquet_interval_s = parquet_interval_s
        self._last_parquet = -math.inf
        self._kept_lines: list[str] = []
        self._opened = False
        self._parquet_dirty = False
        self._read(resume)

    def _read(self, resume: bool) -> None:
        """Check the directory and read the journal; writes nothing (a refused sweep leaves no trace)."""
        j = self.dir / JOURNAL
        if self.dir.exists() and not self.dir.is_dir():
            raise SweepError(f"{self.dir}: --out exists and is not a directory")
        if j.exists() and not resume:
            raise SweepError(f"{self.dir}: holds the results of a sweep ({JOURNAL}); pass --resume to continue "
                             "it, or choose another --out")
        if not j.exists() and self.dir.is_dir():
            # files this sweep would write, in a folder that holds no sweep: someone else's (never overwritten)
            theirs = sorted(n for n in OUTPUT_FILES if (self.dir / n).exists())
            if theirs:
                raise SweepError(f"{self.dir}: holds {', '.join(theirs)} but no sweep journal ({JOURNAL}): not "
                                 "written by a sweep, not overwritten; choose another --out")
        meta_path = self.dir / META
        if resume and meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text())
            except (OSError, ValueError) as exc:
                raise SweepError(f"{meta_path}: unreadable ({exc}); cannot resume") from None
            if meta.get("name") != self.spec.name:
                raise SweepError(f"{self.dir}: holds sweep {meta.get('name')!r}, not {self.spec.name!r}; "
                                 "choose another --out")
        if j.exists():
            lines = j.read_text().split("\n")
            for i, line in enumerate(lines):
                if not line.strip():
                    continue
                try:
                    row = json.loads(line)
                    if not isinstance(row, dict) or "case_id" not in row:
                        raise ValueError("not a case row")
                except ValueError:
                    if i >= len(lines) - 2:          # the last line, cut short by a kill
                        self.dropped_partial += 1
                        continue
                    raise SweepError(f"{j}:{i + 1}: not a case row; cannot resume from a damaged journal") \
                        from None
                self._kept_lines.append(line)
                if row["case_id"] in self.ids:
                    self.rows[row["case_id"]] = row
                else:
                    self.foreign += 1

    def open(self) -> None:
        """Create the directory and files (journal without a cut last line, CSV, Parquet, sweep.json)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        j, meta_path = self.dir / JOURNAL, self.dir / META
        if self.dropped_partial or (j.exists() and j.stat().st_size and not j.read_bytes().endswith(b"\n")):
            _atomic_write_text(j, "".join(x + "\n" for x in self._kept_lines))   # without the cut line
        _atomic_write_text(meta_path, json.dumps({"name": self.spec.name, "spec": self.spec.source,
                                                  "base": self.spec.base, "cases": len(self.ids),
                                                  "columns": self.cols}, indent=2) + "\n")
        self._write_csv_all()
        self.write_parquet()
        self._journal = open(j, "a", encoding="utf-8")
        self._csv_fh = open(self.dir / RESULTS_CSV, "a", newline="", encoding="utf-8")
        self._csv = csv.DictWriter(self._csv_fh, fieldnames=self.cols, extrasaction="ignore")
        self._opened = True

    @property
    def done_ids(self) -> set[str]:
        return set(self.rows)

    def add(self, rows: Iterable[dict]) -> None:
        """Record finished cases: journal (fsynced) and CSV at once, Parquet at most once a second."""
        rows = list(rows)
        for r in rows:
            self.rows[r["case_id"]] = r
            self._journal.write(json.dumps(r, default=_json_default) + "\n")
            self._csv.writerow(_csv_row(r))
        self._csv_fh.flush()                 # rebuilt from the journal on --resume
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self._parquet_dirty = True
        self.flush_parquet_if_due()

    def flush_parquet_if_due(self) -> None:
        """Rewrite results.parquet if rows were added and the last rewrite is a second old."""
        if self._parquet_dirty and time.monotonic() - self._last_parquet >= self.parquet_interval_s:
            self.write_parquet()

    def sorted_rows(self) -> list[dict]:
        return sorted(self.rows.values(), key=lambda r: r["case_index"])

    def write_parquet(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = [{c: r.get(c) for c in self.cols} for r in self.sorted_rows()]
        table = pa.Table.from_pylist(rows, schema=self.schema)
        path = self.dir / RESULTS_PARQUET
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        self._last_parquet = time.monotonic()
        self._parquet_dirty = False

    def _write_csv_all(self) -> None:
        path = self.dir / RESULTS_CSV
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=self.cols, extrasaction="ignore")
            w.writeheader()
            for r in self.sorted_rows():
                w.writerow(_csv_row(r))
        os.replace(tmp, path)

    def close(self) -> None:
        """Final files: CSV and Parquet rewritten in case order."""
        if not self._opened:
            return
        self._opened = False
        for fh in (self._journal, self._csv_fh):
            fh.close()
        self._write_csv_all()
        self.write_parquet()


def _json_default(v):
    if hasattr(v, "item"):          # numpy scalar
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def _csv_row(r: Mapping) -> dict:
    return {k: ("" if v is None else v) for k, v in r.items()}


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


# -- progress -------------------------------------------------------------------------------------------
@dataclass
class Progress:
    """Counts and rates of a running sweep; ``line()`` is what the terminal shows."""

    total: int
    done: int = 0
    skipped: int = 0
    counts: dict = field(default_factory=lambda: {s: 0 for s in STATUSES})
    sim_s: float = 0.0
    t0: float = field(default_factory=time.monotonic)

    def add(self, row: Mapping) -> None:
        self.done += 1
        self.counts[row["status"]] = self.counts.get(row["status"], 0) + 1
        self.sim_s += float(row.get("sim_time_s") or 0.0)

    @property
    def ran(self) -> int:
        return self.done - self.skipped

    def line(self) -> str:
        el = max(time.monotonic() - self.t0, 1e-9)
        rate = self.ran / el
        left = self.total - self.done
        eta = f"{left / rate:6.0f} s" if rate > 0 else "     ? s"
        return (f"[sweep] {self.done}/{self.total} done, {rate:5.2f} cases/s, {self.sim_s / el:6.1f} sim-s/s, "
                f"ETA {eta}, {self.counts['unstable']} unstable, {self.counts['error']} errors")


# -- the cluster ----------------------------------------------------------------------------------------
@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None,
                dashboard_address: str | None = "127.0.0.1:8787", wait_workers_s: float = 30.0,
                log: Callable[[str], None] = print):
    """A ``distributed.Client``: on an embedded LocalCluster (``workers`` processes) or ``scheduler``."""
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect: {exc}", code=3) from None
    else:
        n = int(workers or os.cpu_count() or 1)
        # With the dashboard off, distributed's scheduler still serves its HTTP routes (health,
        # metrics) on 8787 by default; bind those to a free port so 'none' takes no fixed port.
        off = {} if dashboard_address else {"scheduler_kwargs": {"dashboard": False,
                                                                 "dashboard_address": "127.0.0.1:0"}}
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=dashboard_address or None,
                                   silence_logs=logging.ERROR, **off)
        except (RuntimeError, OSError, TimeoutError) as exc:
            cause = exc.__cause__ or exc.__context__
            raise SweepError(f"cannot start the embedded LocalCluster: {exc}"
                             + (f" ({cause})" if cause else ""), code=3) from None
        client = Client(cluster)
    try:
        try:
            client.wait_for_workers(1, timeout=wait_workers_s)
        except TimeoutError:
            raise SweepError(f"no worker joined scheduler {client.scheduler.address} within "
                             f"{wait_workers_s:g} s", code=3) from None
        _check_workers(client)
        info = client.scheduler_info()
        nw = len(info.get("workers", {}))
        threads = sum(w.get("nthreads", 0) for w in info.get("workers", {}).values())
        where = "embedded LocalCluster" if cluster is not None else f"scheduler {scheduler}"
        log(f"[sweep] {where} at {client.scheduler.address}: {nw} workers, {threads} threads")
        log(f"[sweep] dashboard: {client.dashboard_link if dashboard_address or scheduler else 'off'}")
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _check_workers(client) -> None:
    """Every worker can import this package (docs/sweep.md: install it on every worker)."""
    def probe():          # nested: sent by value, so it runs even where the package is missing
        try:
            import sim_bridge.sweep.run  # noqa: F401
            from importlib import metadata
            return "ok " + metadata.version("slungload")
        except Exception as exc:   # reported per worker below
            return f"{type(exc).__name__}: {exc}"

    bad = {w: r for w, r in client.run(probe).items() if not str(r).startswith("ok")}
    if bad:
        w, r = next(iter(bad.items()))
        raise SweepError(f"{len(bad)} worker(s) cannot run slungload cases (install the package on every "
                         f"worker), e.g. {w}: {r}", code=3)


# -- the sweep -------------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    total: int
    skipped: int
    ran: int
    lost: int
    counts: dict
    wall_s: float
    sim_s: float
    rows: list[dict]


def execute(client, spec: SweepSpec, todo: list[Case], store: ResultStore, progress: Progress,
            show: Callable[[str, bool], None]) -> int:
    """Run ``todo`` on ``client``, recording each result at once; returns the number of lost cases."""
    from distributed import as_completed

    if not todo:
        return 0
    by_key = {f"slungload-{c.case_id}": c for c in todo}
    [base] = client.scatter([spec.base_scenario], broadcast=True)
    futures = client.map(run_case, [base] * len(todo), [dict(c.params) for c in todo],
                         key=list(by_key), pure=False)
    lost = 0
    last_show = 0.0
    ac = as_completed(futures, with_results=False)
    del futures
    while not ac.is_empty():
        batch = ac.next_batch(block=False)
        if not batch:
            store.flush_parquet_if_due()            # rows of the last batch reach Parquet within a second
            time.sleep(RESULT_POLL_S)
            continue
        rows = []
        for f in batch:
            case = by_key[f.key]
            if f.status == "finished":
                out = f.result()
            elif f.status == "error":
                exc = f.exception()
                out = {"status": "error", "message": f"{type(exc).__name__}: {exc}", "worker": ""}
            else:                 # cancelled (scheduler lost): not recorded, --resume reruns it
                lost += 1
                f.release()
                continue
            f.release()
            row = {"case_id": case.case_id, "case_index": case.index, "draw": case.draw, **case.params, **out}
            rows.append(row)
            progress.add(row)
        if rows:
            store.add(rows)
        now = time.monotonic()
        if now - last_show >= 1.0 or progress.done == progress.total:
            show(progress.line(), progress.done == progress.total)
            last_show = now
    return lost


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, dashboard_address: str | None = "127.0.0.1:8787", report: bool = True,
              heatmaps: list[tuple[str, str]] | None = None,
              log: Callable[[str], None] | None = None, max_cases: int | None = None) -> SweepResult:
    """Run (or continue) a sweep into ``out_dir`` (module docstring); raises :class:`SweepError`."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    tty = sys.stderr.isatty()

    def show(line: str, final: bool) -> None:
        if tty:
            sys.stderr.write("\r" + line + ("\n" if final else ""))
            sys.stderr.flush()
        else:
            log(line)

    try:
        spec.check_size(MAX_CASES if max_cases is None else int(max_cases))     # before expanding a case
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    cases = spec.cases()
    store = ResultStore(out_dir, spec, cases, resume=resume)
    done = store.done_ids
    todo = [c for c in cases if c.case_id not in done]
    progress = Progress(total=len(cases))
    for r in store.sorted_rows():
        progress.add(r)
    progress.skipped = progress.done
    progress.sim_s = 0.0
    if resume:
        log(f"[sweep] resume: {progress.skipped} of {len(cases)} cases already recorded, {len(todo)} to run"
            + (f" ({store.foreign} rows of other parameters kept in {JOURNAL} only)" if store.foreign else ""))
    log(f"[sweep] {spec.name}: {len(cases)} cases of {spec.duration_s:g} s on base {spec.base} -> {out_dir}")
    lost = 0
    t0 = time.monotonic()
    try:
        if todo:
            with open_client(workers, scheduler, dashboard_address, log=log) as client:
                store.open()
                progress.t0 = time.monotonic()
                lost = execute(client, spec, todo, store, progress, show)
        else:
            store.open()
    finally:
        store.close()
    rows = store.sorted_rows()
    if report:
        from sim_bridge.sweep.report import write_report
        write_report(spec, rows, Path(out_dir), heatmaps=heatmaps)
    return SweepResult(total=len(cases), skipped=progress.skipped, ran=progress.ran, lost=lost,
                       counts=dict(progress.counts), wall_s=time.monotonic() - t0, sim_s=progress.sim_s,
                       rows=rows)
