"""A sweep against the shipped ARGoS reference: where each backend's median falls.

For every (N, K) case of the reference that the sweep ran with the paper's parameters,
every backend, every time point (default: steps 400, 1200, 2000) and every reference
metric (F_w, F_ag, AMDE), the backend's median over its seeds is placed against the
ARGoS quartiles of the same step: ``below`` q25, ``inside`` [q25, q75], or ``above`` q75.
The report counts the cells inside the interquartile range. Runs whose parameters differ
from the paper's (other than N, K, seed, steps, backend and the dynamic backend's own
settings) are left out and counted, since the reference used the paper's.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ConfigError, RunConfig, flatten
from ..reference import REFERENCE_METRICS, ReferenceCase, load_reference
from .sweepdata import (
    PAPER_STEPS,
    backend_order,
    default_out,
    group_runs,
    load_sweeps,
    metric_label,
    output_dir,
    resolve_steps,
    step_label,
)

FREE_KEYS = {"n", "seed", "steps", "backend", "controller.k"}  # what a reference case varies
FREE_PREFIXES = ("dynamic.", "robot.")  # our backend's own settings; the robot is fixed
POSITIONS = ("below", "inside", "above")


def paper_parameter_runs(runs: list[dict]) -> tuple[list[dict], dict[str, int]]:
    """(runs with the paper's parameters and the DW-KNN controller, {reason: count} for
    the others)."""
    default = flatten(RunConfig().to_dict())
    keep: list[dict] = []
    left: dict[str, int] = {}
    for r in runs:
        cfg = flatten(r["config"])
        diff = sorted(k for k in cfg.keys() & default.keys()
                      if k not in FREE_KEYS and not k.startswith(FREE_PREFIXES)
                      and cfg[k] != default[k])
        named = {"controller.name", "controller.selection"} & set(diff)
        if r["params"]["controller"] != "dwknn" and not named:
            diff.append(f"controller={r['params']['controller']}")
        if diff:
            reason = ", ".join(k if "=" in k else f"{k}={cfg[k]}" for k in diff)
            left[reason] = left.get(reason, 0) + 1
        else:
            keep.append(r)
    return keep, left


def position(value: float, q25: float, q75: float) -> str:
    """'below', 'inside' or 'above' the interval [q25, q75]; 'n/a' for NaN."""
    if not np.isfinite(value):
        return "n/a"
    return "below" if value < q25 else "above" if value > q75 else "inside"


def validation_rows(runs: list[dict], reference: dict[tuple[int, int], ReferenceCase],
                    steps: tuple[int, ...]) -> list[dict[str, Any]]:
    """One row per (backend, N, K, step, metric) of the cases both have."""
    rows = []
    for (backend, n, k), rs in group_runs(runs, ["backend", "n", "k"]).items():
        case = reference.get((n, k))
        if case is None:
            continue
        dt = rs[0]["params"]["dt"]
        for t in steps:
            ref = case.at(t)
            for m in REFERENCE_METRICS:
                vals = np.array([r["metrics"][m][t] for r in rs if m in r["metrics"]])
                med = float(np.nanmedian(vals)) if np.any(np.isfinite(vals)) else float("nan")
                q25, rmed, q75 = ref[m]
                rows.append({"backend": backend, "n": n, "k": k, "seeds": len(vals), "step": t,
                             "time_s": round(t * dt, 9), "metric": m, "backend_median": med,
                             "reference_q25": q25, "reference_median": rmed,
                             "reference_q75": q75, "position": position(med, q25, q75)})
    return rows


def validate_sweep(sweep_dir: str | Path | Sequence[str | Path], reference: str = "argos",
                   at: list[int] | tuple[int, ...] | None = None,
                   out: str | Path | None = None) -> list[Path]:
    """Write ``validation.md`` and ``validation.csv`` (default into SWEEP_DIR/plots)."""
    all_runs = load_sweeps(sweep_dir)
    ref, runs, left, steps = check_validation(all_runs, reference, at)
    rows = validation_rows(runs, ref, steps)
    out_dir = Path(out) if out else default_out(sweep_dir, "plots")
    output_dir(out_dir)
    p_csv, p_md = out_dir / "validation.csv", out_dir / "validation.md"
    with open(p_csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    missing = sorted(set(ref) - {(r["params"]["n"], r["params"]["k"]) for r in runs})
    p_md.write_text(validation_markdown(rows, reference, left, runs[0]["params"]["dt"], steps,
                                        missing))
    return [p_md, p_csv]


def check_validation(runs: list[dict], reference: str, at=None):
    """(reference cases, eligible runs, {reason: count} left out, steps), or the error
    that validating these runs would meet, raised before anything is written."""
    try:
        ref = load_reference(reference)
    except ValueError as exc:
        raise ConfigError(f"--reference: {exc}") from exc
    keep, left = paper_parameter_runs(runs)
    keep = [r for r in keep if (r["params"]["n"], r["params"]["k"]) in ref]
    if not keep:
        cases = ", ".join(f"N={n} K={k}" for n, k in ref)
        raise FileNotFoundError("the sweep has no complete DW-KNN runs with the paper's "
                                f"parameters for a reference case ({cases})")
    return ref, keep, left, reference_steps(keep, next(iter(ref.values())), at)


def reference_steps(runs: list[dict], case: ReferenceCase, at) -> tuple[int, ...]:
    """The steps to validate at: ``at`` or the paper's, each held by every run and by the
    reference (every 10th step); ConfigError naming what is allowed otherwise."""
    end = min(len(r["metrics"]["step"]) for r in runs) - 1
    if at is None and end < PAPER_STEPS[-1]:
        raise ConfigError(f"validation at steps {', '.join(map(str, PAPER_STEPS))} needs runs of "
                          f"{PAPER_STEPS[-1]} steps and these have {end}; pass --at with steps "
                          f"0..{end} that are multiples of 10")
    steps = resolve_steps(runs, PAPER_STEPS if at is None else at)
    for t in steps:
        if t not in set(case.step.tolist()):
            raise ConfigError(f"step {t} is not in the reference, which holds every 10th step "
                              f"from {int(case.step[0])} to {int(case.step[-1])}")
    return steps


def validation_markdown(rows: list[dict], reference: str, left: dict[str, int], dt: float,
                        steps: tuple[int, ...], missing: list[tuple[int, int]] | None = None
                        ) -> str:
    """The report: a summary of cells inside the reference IQR, then a table per backend."""
    ref_name = {"argos": "ARGoS"}.get(reference, reference)
    lines = [f"# Validation against {ref_name}", "",
             f"Each cell: the backend's median over its seeds at that time, and where it falls "
             f"against the {ref_name} quartiles of the same step (25 seeds there): below q25, "
             "inside [q25, q75], or above q75. Times in control steps of "
             f"{dt:g} s. The reference's settings are in dwknn_mj/reference/{reference}/README.md.",
             ""]
    if left:
        lines += ["Left out (parameters differ from the paper's, which the reference used): " +
                  "; ".join(f"{c} run(s) with {why}" for why, c in left.items()) + ".", ""]
    if missing:
        lines += ["Reference cases this sweep did not run: "
                  + ", ".join(f"N = {n} K = {k}" for n, k in missing) + ".", ""]
    lines += ["## Summary", "",
              "| backend | cells | inside IQR | below q25 | above q75 | " +
              " | ".join(f"{metric_label(m)} inside" for m in REFERENCE_METRICS) + " |",
              "|" + "---|" * (5 + len(REFERENCE_METRICS))]
    backends = sorted(dict.fromkeys(r["backend"] for r in rows), key=backend_order)
    for b in backends:
        br = [r for r in rows if r["backend"] == b]
        count = {p: sum(r["position"] == p for r in br) for p in POSITIONS}
        per_metric = [f"{sum(r['position'] == 'inside' for r in br if r['metric'] == m)} of "
                      f"{sum(r['metric'] == m for r in br)}" for m in REFERENCE_METRICS]
        lines.append(f"| {b} | {len(br)} | {count['inside']} | {count['below']} | "
                     f"{count['above']} | " + " | ".join(per_metric) + " |")
    for b in backends:
        lines += ["", f"## {b} backend", "",
                  "| N | K | seeds | " + " | ".join(f"{metric_label(m)}, {step_label(t, dt)}"
                                                   for t in steps for m in REFERENCE_METRICS) + " |",
                  "|" + "---|" * (3 + len(steps) * len(REFERENCE_METRICS))]
        cases = list(dict.fromkeys((r["n"], r["k"]) for r in rows if r["backend"] == b))
        for n, k in cases:
            cell = {(r["step"], r["metric"]): r for r in rows
                    if r["backend"] == b and r["n"] == n and r["k"] == k}
            seeds = next(iter(cell.values()))["seeds"]
            lines.append(f"| {n} | {k} | {seeds} | " + " | ".join(
                f"{cell[(t, m)]['backend_median']:.3f} {cell[(t, m)]['position']}"
                for t in steps for m in REFERENCE_METRICS) + " |")
    return "\n".join(lines) + "\n"
