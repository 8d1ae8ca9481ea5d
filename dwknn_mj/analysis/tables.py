"""Summary tables of a sweep: median [IQR] over seeds of every metric at a few times.

The times are ones the runs have: the paper's steps 400, 1200, 2000 for runs that long,
otherwise 1/5, 3/5 and the end of the shortest run; asked-for times beyond a run's end
are refused rather than read from its last row.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .sweepdata import (
    canonical_key,
    controller_label,
    grid_keys,
    group_runs,
    metric_columns,
    metric_label,
    resolve_steps,
    step_label,
)

FIXED_KEYS = ("backend", "n", "k", "controller")


def table_keys(runs: list[dict]) -> list[str]:
    """backend, n, k, controller, then every other grid key except the seed."""
    fixed_canon = {canonical_key(k) for k in FIXED_KEYS} | {"controller.selection",
                                                            "controller.name"}
    extra = [k for k in grid_keys(runs) if k not in ("seed", "seeds")
             and canonical_key(k) not in fixed_canon]
    fixed = [k for k in FIXED_KEYS if k != "k" or any(r["params"]["k"] is not None for r in runs)]
    return [*fixed, *extra]


def summary_table(runs: list[dict], out_dir: Path, at: list[int] | None = None) -> list[Path]:
    """``summary.csv`` and ``summary.md``: median [IQR] of each metric at each time."""
    steps = resolve_steps(runs, at)
    keys = table_keys(runs)
    metrics = metric_columns(runs)
    dt = runs[0]["params"]["dt"]
    header = [*keys, "runs"]
    for t in steps:
        header += [f"{m}_step{t}_median" for m in metrics] + [f"{m}_step{t}_iqr" for m in metrics]
    rows = []
    md_cells: dict[int, list[str]] = {t: [] for t in steps}
    for gvals, rs in group_runs(runs, keys).items():
        row: list = [*gvals, len(rs)]
        shown = [controller_label(v) if k == "controller" else str(v)
                 for k, v in zip(keys, gvals, strict=True)]
        for t in steps:
            meds, iqrs, cells = [], [], []
            for m in metrics:
                vals = np.array([r["metrics"][m][t] for r in rs])
                if np.any(np.isfinite(vals)):
                    q1, q2, q3 = np.nanpercentile(vals, [25, 50, 75])
                else:
                    q1 = q2 = q3 = float("nan")
                meds.append(q2)
                iqrs.append(q3 - q1)
                cells.append(f"{q2:.3f} [{q3 - q1:.3f}]")
            row += meds + iqrs
            md_cells[t].append("| " + " | ".join([*shown, str(len(rs)), *cells]) + " |")
        rows.append(row)
    md = []
    for t in steps:  # one table per time point, so each stays readable
        md += [f"## {step_label(t, dt)}", "",
               "| " + " | ".join([*keys, "runs", *(metric_label(m) for m in metrics)]) + " |",
               "|" + "---|" * (len(keys) + 1 + len(metrics)), *md_cells[t], ""]
    p_csv = out_dir / "summary.csv"
    with open(p_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    p_md = out_dir / "summary.md"
    p_md.write_text(f"Median [IQR] over seeds at each time (control steps of {dt:g} s; every "
                    "time shown is one the runs have).\n\n" + "\n".join(md))
    return [p_csv, p_md]
