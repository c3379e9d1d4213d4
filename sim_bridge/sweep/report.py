"""Sweep reports: success-rate tables, heatmaps over two grid axes, box/violin plots over random draws.

The metric columns are those of the thesis's Tables 3.3/3.4 (max swing, max x displacement, time to
damp to 3 deg) plus the tracking errors, so the grid-point table of the shipped ``table3_3`` and
``table3_4`` specs reads like the thesis's tables.

Written next to the results (``DIR/report.md`` and ``DIR/report_*.png``) by
``slungload sweep`` at the end of every run (also after ``--resume``). A case
succeeds when its ``status`` is ``ok`` (ran and stable, ``companion.metrics``).
Metric cells average the successful cases only: an unstable run's swing or
tracking error says nothing about the controller's performance, so such a
cell shows the success rate instead of a number.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

#: metrics shown in heatmaps and box plots (metrics.json keys)
REPORT_METRICS = (("max_swing_deg", "max swing (deg)"), ("max_quad_displacement_m", "max x displacement (m)"),
                  ("time_to_damp_3deg_s", "time to damp to 3 deg (s)"),
                  ("max_xy_error_m", "max XY error (m)"), ("rms_xy_error_m", "RMS XY error (m)"))
MAX_HEATMAP_PAIRS = 3
MAX_BOX_POINTS = 30
MAX_TABLE_ROWS = 200


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _mean_ok(rows: Sequence[Mapping], key: str) -> float:
    vals = [r.get(key) for r in rows if r["status"] == "ok" and r.get(key) is not None]
    return float(np.mean(vals)) if vals else math.nan


def success_table(rows: Sequence[Mapping], axis: str) -> list[str]:
    """Markdown table: per value of ``axis``, cases, success rate, unstable, errors."""
    values = list(dict.fromkeys(r.get(axis) for r in rows))
    out = [f"| {axis} | cases | ok | success | unstable | errors |", "|---|---|---|---|---|---|"]
    for v in values:
        sel = [r for r in rows if r.get(axis) == v]
        ok = sum(r["status"] == "ok" for r in sel)
        out.append(f"| {_fmt(v)} | {len(sel)} | {ok} | {100 * ok / len(sel):.0f} % | "
                   f"{sum(r['status'] == 'unstable' for r in sel)} | {sum(r['status'] == 'error' for r in sel)} |")
    return out


def grid_point_table(rows: Sequence[Mapping], axes: Sequence[str]) -> list[str]:
    """Markdown table: per grid point, success rate and the mean of each report metric over ok cases."""
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(a) for a in axes), []).append(r)
    head = [*axes, "cases", "success"] + [label for _, label in REPORT_METRICS]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, sel in list(groups.items())[:MAX_TABLE_ROWS]:
        ok = sum(r["status"] == "ok" for r in sel)
        cells = [_fmt(v) for v in key] + [str(len(sel)), f"{100 * ok / len(sel):.0f} %"]
        cells += [_fmt(_mean_ok(sel, k)) if ok else ("unstable" if any(r["status"] == "unstable" for r in sel)
                                                    else "error") for k, _ in REPORT_METRICS]
        out.append("| " + " | ".join(cells) + " |")
    if len(groups) > MAX_TABLE_ROWS:
        out.append(f"\n({len(groups) - MAX_TABLE_ROWS} more grid points in results.csv)")
    return out


def heatmap(rows: Sequence[Mapping], x: str, y: str, path: Path, title: str) -> Path:
    """One PNG: success rate and each report metric (mean over ok cases) over grid axes ``x`` and ``y``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = list(dict.fromkeys(r.get(x) for r in rows))
    ys = list(dict.fromkeys(r.get(y) for r in rows))
    panels = [("__success__", "success rate")] + list(REPORT_METRICS)
    ncol = 3
    nrow = -(-len(panels) // ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(ncol * max(3.6, 0.55 * len(xs) + 1.6),
                                                 nrow * (0.45 * len(ys) + 2.4)), squeeze=False)
    for ax in axs.flat[len(panels):]:
        ax.axis("off")
    for ax, (key, label) in zip(axs.flat, panels):
        m = np.full((len(ys), len(xs)), np.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                sel = [r for r in rows if r.get(x) == xv and r.get(y) == yv]
                if not sel:
                    continue
                if key == "__success__":
                    m[i, j] = sum(r["status"] == "ok" for r in sel) / len(sel)
                else:
                    m[i, j] = _mean_ok(sel, key)
        cmap = "RdYlGn" if key == "__success__" else "viridis"
        im = ax.imshow(m, aspect="auto", origin="lower", cmap=cmap,
                       vmin=0.0 if key == "__success__" else None, vmax=1.0 if key == "__success__" else None)
        ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=45 if len(xs) > 6 else 0)
        ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys])
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(label, fontsize=9)
        for i in range(len(ys)):
            for j in range(len(xs)):
                txt = "x" if not np.isfinite(m[i, j]) else f"{m[i, j]:.3g}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="k",
                        bbox={"boxstyle": "round,pad=0.15", "fc": "w", "ec": "none", "alpha": 0.6})
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(title + " (means over ok cases; x: no ok case, or never damped)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def box_plot(rows: Sequence[Mapping], axes: Sequence[str], key: str, label: str, path: Path, title: str) -> Path:
    """One PNG: distribution of ``key`` over the random draws (ok cases) at each grid point (violin + box)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(a) for a in axes), []).append(r)
    keys = list(groups)[:MAX_BOX_POINTS]
    data = [[float(r[key]) for r in groups[k] if r["status"] == "ok" and r.get(key) is not None] for k in keys]
    labels = [", ".join(_fmt(v) for v in k) or "all" for k in keys]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * len(keys) + 2), 4.0))
    pos = [i for i, d in enumerate(data) if len(d) >= 2]
    if pos:
        ax.violinplot([data[i] for i in pos], positions=pos, showextrema=False)
    ax.boxplot([d if d else [np.nan] for d in data], positions=range(len(data)), widths=0.25)
    ax.set_xticks(range(len(keys)), labels, rotation=60 if len(keys) > 4 else 0, fontsize=7)
    ax.set_xlabel(", ".join(axes) or "all cases")
    ax.set_ylabel(label)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(spec, rows: Sequence[Mapping], out_dir: Path,
                 heatmaps: Sequence[tuple[str, str]] | None = None) -> Path:
    """``report.md`` plus PNGs in ``out_dir`` (module docstring); returns the Markdown path.

    ``heatmaps``: pairs of grid axes (x, y) to draw; default the first
    ``MAX_HEATMAP_PAIRS`` pairs of the grid axes with more than one value.
    """
    out_dir = Path(out_dir)
    for old in out_dir.glob("report_*.png"):        # figures of an earlier report of this sweep
        old.unlink()
    rows = list(rows)
    n = len(rows)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "unstable", "error")}
    sim_s = sum(float(r.get("sim_time_s") or 0.0) for r in rows)
    wall = sum(float(r.get("wall_time_s") or 0.0) for r in rows)
    lines = [f"# Sweep {spec.name}", "",
             f"Base scenario `{spec.base}`, {spec.duration_s:g} s per case, {spec.n_cases} cases "
             f"({n} recorded): {counts['ok']} ok, {counts['unstable']} unstable, {counts['error']} errors. "
             f"{sim_s:.0f} simulated seconds in {wall:.0f} worker-seconds"
             + (f" ({sim_s / wall:.0f}x real time per worker)." if wall > 0 else "."), "",
             "Results: `results.csv`, `results.parquet` (one row per case). Metric columns average the "
             "ok cases only.", ""]
    grid_axes = spec.varying_grid_axes
    if spec.samples:
        lines += [f"Random draws: {spec.samples} per grid point (seed {spec.seed}) of "
                  + ", ".join(f"{a} ~ {d['dist']}" for a, d in spec.random.items()), ""]
    if not rows:
        path = out_dir / "report.md"
        path.write_text("\n".join(lines) + "\n")
        return path
    lines += ["## Success rate", ""]
    for a in grid_axes:
        lines += success_table(rows, a) + [""]
    lines += ["## Grid points", ""] + grid_point_table(rows, grid_axes) + [""]
    pairs = list(heatmaps) if heatmaps else list(itertools.combinations(grid_axes, 2))[:MAX_HEATMAP_PAIRS]
    if pairs:
        lines += ["## Heatmaps", ""]
        for x, y in pairs:
            p = heatmap(rows, x, y, out_dir / f"report_heatmap_{x}_{y}.png", f"{spec.name}: {y} vs {x}")
            lines += [f"![{y} vs {x}]({p.name})", ""]
    if spec.samples >= 2:
        lines += ["## Distributions over the random draws", ""]
        for key, label in REPORT_METRICS:
            p = box_plot(rows, grid_axes, key, label, out_dir / f"report_box_{key}.png",
                         f"{spec.name}: {label} over {spec.samples} draws")
            lines += [f"![{label}]({p.name})", ""]
    errors = [r for r in rows if r["status"] != "ok" and r.get("message")]
    if errors:
        lines += ["## Failed cases", "", "| case_id | status | message |", "|---|---|---|"]
        for r in errors[:20]:
            lines.append(f"| {r['case_id']} | {r['status']} | {str(r['message']).replace('|', '/')[:200]} |")
        if len(errors) > 20:
            lines.append(f"\n({len(errors) - 20} more in results.csv)")
        lines.append("")
    path = out_dir / "report.md"
    tmp = path.with_name("report.md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path
