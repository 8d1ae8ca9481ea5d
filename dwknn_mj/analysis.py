"""Reading a sweep back: Figure 3, summary tables, and paired comparisons.

``plot_sweep`` draws Figure 3 of the paper (median and interquartile band over seeds of
F_w, F_ag and AMDE against time, a panel per metric, a line per K, a figure per N and
backend), the Figure 2 snapshots, and a table of the metrics at t = 400, 1200, 2000.
``compare`` pairs runs that differ only in the backend (or only in the neighbour
selection): same seed, hence same initial poses and noise streams. For each (N, K) it
overlays the two median curves and reports the paired difference at the last step with a
bootstrap 95 % confidence interval and a Wilcoxon signed-rank p-value.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from .results import OutputError, load_run, run_status
from .sweep import read_manifest

METRICS = (("fw", "F_w"), ("fag", "F_ag"), ("amde", "AMDE [m]"))
TABLE_STEPS = (400, 1200, 2000)


def load_sweep(sweep_dir: str | Path) -> list[dict]:
    """Every complete run of a sweep: params (backend, n, k, seed, selection, ...), metrics
    columns and health counters. A damaged manifest or run folder is refused with one line
    naming the file (:func:`dwknn_mj.sweep.read_manifest`, :func:`dwknn_mj.results.load_run`)."""
    sweep_dir = Path(sweep_dir)
    manifest = read_manifest(sweep_dir)
    out = []
    for rid in sorted(manifest["runs"]):
        rdir = sweep_dir / "runs" / rid
        if run_status(rdir) != "complete":
            continue
        run = load_run(rdir, arrays=False)
        cfg = run["config"]
        params = {"backend": cfg.backend, "n": cfg.n, "k": getattr(cfg.controller.params, "k", None),
                  "seed": cfg.seed, "selection": cfg.controller.name, "steps": cfg.steps}
        out.append({"id": rid, "dir": rdir, "params": params, "metrics": run["metrics"],
                    "health": run["meta"]["health"], "wall_s": run["info"].get("wall_time_s")})
    if not out:
        raise OutputError(f"sweep '{sweep_dir}' has no complete runs yet")
    return out


def band(curves: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median, 25th and 75th percentile over runs (NaN-aware), per step."""
    a = np.vstack(curves)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return (np.nanmedian(a, axis=0), np.nanpercentile(a, 25, axis=0),
                    np.nanpercentile(a, 75, axis=0))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure3_panel(runs: list[dict], title: str):
    """The Figure 3 layout for one group of runs: a panel per metric, a line per K."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    by_k: dict[int, list[dict]] = defaultdict(list)
    for r in runs:
        by_k[r["params"]["k"]].append(r)
    for ax, (key, label) in zip(axes, METRICS, strict=True):
        for k in sorted(by_k):
            med, lo, hi = band([r["metrics"][key] for r in by_k[k]])
            t = np.arange(len(med))
            ax.plot(t, med, lw=1.3, label=f"K = {k} ({len(by_k[k])} runs)")
            ax.fill_between(t, lo, hi, alpha=0.25)
        ax.set_xlabel("step (0.1 s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure3(runs: list[dict], out_dir: Path) -> list[Path]:
    """One figure per (backend, N, selection): three panels, a line per K."""
    plt = _plt()
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in runs:
        p = r["params"]
        groups[(p["backend"], p["n"], p["selection"])].append(r)
    paths = []
    for (backend, n, sel), rs in sorted(groups.items()):
        fig = figure3_panel(rs, f"{sel.upper()}, {backend} backend, N = {n}: median and IQR "
                            "over seeds")
        p = out_dir / f"figure3_{backend}_n{n}_{sel}.png"
        fig.savefig(p, dpi=150)
        fig.savefig(p.with_suffix(".pdf"))
        plt.close(fig)
        paths.append(p)
    return paths


def summary_table(runs: list[dict], out_dir: Path) -> list[Path]:
    """Median [IQR] of each metric at t = 400, 1200, 2000 per (backend, N, K, selection)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in runs:
        p = r["params"]
        groups[(p["backend"], p["n"], p["k"], p["selection"])].append(r)
    header = ["backend", "n", "k", "selection", "runs"]
    for t in TABLE_STEPS:
        header += [f"{key}_t{t}_median" for key, _ in METRICS]
        header += [f"{key}_t{t}_iqr" for key, _ in METRICS]
    rows, md = [], []
    md.append("| backend | N | K | selection | runs | " + " | ".join(
        f"{label} t={t}" for t in TABLE_STEPS for _, label in METRICS) + " |")
    md.append("|" + "---|" * (5 + len(TABLE_STEPS) * len(METRICS)))
    for key_, rs in sorted(groups.items()):
        row: list = [*key_, len(rs)]
        cells = []
        for t in TABLE_STEPS:
            meds, iqrs = [], []
            for key, _ in METRICS:
                vals = np.array([r["metrics"][key][min(t, len(r["metrics"][key]) - 1)] for r in rs])
                q1, q2, q3 = np.nanpercentile(vals, [25, 50, 75])
                meds.append(q2)
                iqrs.append(q3 - q1)
                cells.append(f"{q2:.3f} [{q3 - q1:.3f}]")
            row += meds + iqrs
        rows.append(row)
        md.append(f"| {key_[0]} | {key_[1]} | {key_[2]} | {key_[3]} | {len(rs)} | " +
                  " | ".join(cells) + " |")
    p_csv = out_dir / "summary.csv"
    with open(p_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    p_md = out_dir / "summary.md"
    p_md.write_text("Median [IQR] over seeds; a step beyond a run's end reads its last row.\n\n"
                    + "\n".join(md) + "\n")
    return [p_csv, p_md]


def plot_sweep(sweep_dir: str | Path, out: str | Path | None = None) -> list[Path]:
    """Figure 3 per (backend, N), Figure 2 (K = 3 or the first K, seed 0), summary tables."""
    from .render.figures import figure2

    runs = load_sweep(sweep_dir)
    out_dir = Path(out) if out else Path(sweep_dir) / "plots"
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = figure3(runs, out_dir)
    paths += summary_table(runs, out_dir)
    for backend in sorted({r["params"]["backend"] for r in runs}):
        pick = []
        for n in sorted({r["params"]["n"] for r in runs}):
            cands = [r for r in runs if r["params"]["backend"] == backend and r["params"]["n"] == n]
            ks = sorted({r["params"]["k"] for r in cands})
            k = 3 if 3 in ks else ks[0]
            cands = sorted((r for r in cands if r["params"]["k"] == k),
                           key=lambda r: (r["params"]["selection"] != "dwknn", r["params"]["seed"]))
            pick.append(cands[0]["dir"])
        steps = min(runs[0]["params"]["steps"], 2000)
        at = tuple(sorted({0, min(400, steps), min(1200, steps), steps}))
        paths += figure2(pick, out_dir / f"figure2_{backend}", steps=at)
    return paths


# -- paired comparisons --------------------------------------------------------------------
def paired_stats(diff: np.ndarray, rng_seed: int = 0) -> dict[str, float]:
    """Mean paired difference, its percentile-bootstrap 95 % CI (10,000 resamples) and the
    Wilcoxon signed-rank p-value (NaN when every difference is zero or n < 2)."""
    from scipy import stats

    diff = np.asarray(diff, dtype=float)
    diff = diff[np.isfinite(diff)]
    out = {"n_pairs": int(len(diff)), "mean_diff": float(np.mean(diff)) if len(diff) else np.nan,
           "median_diff": float(np.median(diff)) if len(diff) else np.nan,
           "ci_low": np.nan, "ci_high": np.nan, "wilcoxon_p": np.nan}
    if len(diff) >= 2:
        rng = np.random.default_rng(rng_seed)
        idx = rng.integers(0, len(diff), (10_000, len(diff)))
        means = diff[idx].mean(axis=1)
        out["ci_low"], out["ci_high"] = (float(x) for x in np.percentile(means, [2.5, 97.5]))
        if np.any(diff != 0):
            out["wilcoxon_p"] = float(stats.wilcoxon(diff).pvalue)
    return out


def compare(sweep_dir: str | Path, out: str | Path | None = None, what: str = "backend"
            ) -> list[Path]:
    """Kinematic vs dynamic (``what='backend'``) or DW-KNN vs KNN (``'selection'``)."""
    plt = _plt()
    runs = load_sweep(sweep_dir)
    a_name, b_name = ("kinematic", "dynamic") if what == "backend" else ("dwknn", "knn")
    other = "selection" if what == "backend" else "backend"
    out_dir = Path(out) if out else Path(sweep_dir) / f"compare-{what}"
    out_dir.mkdir(parents=True, exist_ok=True)
    pairs: dict[tuple, dict[int, dict[str, dict]]] = defaultdict(lambda: defaultdict(dict))
    for r in runs:
        p = r["params"]
        pairs[(p[other], p["n"], p["k"])][p["seed"]][p[what]] = r
    lines = [f"# {a_name} vs {b_name}", "",
             f"Paired by seed (same initial poses and noise streams). Difference = {b_name} - "
             f"{a_name} at the last step; 95 % CI: percentile bootstrap of the mean difference; "
             "p: Wilcoxon signed-rank.", ""]
    table = ["| " + other + " | N | K | pairs | metric | " + a_name + " median | " + b_name +
             " median | mean diff | 95 % CI | p |", "|---|---|---|---|---|---|---|---|---|---|"]
    records, paths = [], []
    for (o, n, k), by_seed in sorted(pairs.items()):
        both = {s: v for s, v in by_seed.items() if a_name in v and b_name in v}
        if not both:
            continue
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
        for ax, (key, label) in zip(axes, METRICS, strict=True):
            a_cur = [v[a_name]["metrics"][key] for v in both.values()]
            b_cur = [v[b_name]["metrics"][key] for v in both.values()]
            for name, cur in ((a_name, a_cur), (b_name, b_cur)):
                med, lo, hi = band(cur)
                ax.plot(med, label=name)
                ax.fill_between(np.arange(len(med)), lo, hi, alpha=0.25)
            ax.set_ylabel(label)
            ax.set_xlabel("step (0.1 s)")
            ax.grid(alpha=0.3)
            last_a = np.array([c[-1] for c in a_cur])
            last_b = np.array([c[-1] for c in b_cur])
            st = paired_stats(last_b - last_a)
            rec = {other: o, "n": n, "k": k, "metric": key, "median_" + a_name: float(np.median(last_a)),
                   "median_" + b_name: float(np.median(last_b)), **st}
            records.append(rec)
            table.append(f"| {o} | {n} | {k} | {st['n_pairs']} | {label} | {np.median(last_a):.4f} | "
                         f"{np.median(last_b):.4f} | {st['mean_diff']:+.4f} | "
                         f"[{st['ci_low']:+.4f}, {st['ci_high']:+.4f}] | {st['wilcoxon_p']:.3g} |")
        axes[0].legend()
        fig.suptitle(f"{a_name} vs {b_name}: {other} = {o}, N = {n}, K = {k}, {len(both)} seeds")
        fig.tight_layout()
        p = out_dir / f"compare_{o}_n{n}_k{k}.png"
        fig.savefig(p, dpi=130)
        plt.close(fig)
        paths.append(p)
    if not records:
        raise OutputError(f"sweep '{sweep_dir}' has no runs paired by {what}")
    lines += table
    if what == "backend":
        dyn = [r for r in runs if r["params"]["backend"] == "dynamic" and r["health"]]
        if dyn:
            lines += ["", "## Dynamic runs: wheel slip and collisions", "",
                      "| N | K | runs | mean slip % | max slip % | contacts per step | "
                      "deepest penetration mm | max tilt deg |", "|---|---|---|---|---|---|---|---|"]
            g: dict[tuple, list[dict]] = defaultdict(list)
            for r in dyn:
                g[(r["params"]["n"], r["params"]["k"])].append(r)
            for (n, k), rs in sorted(g.items()):
                h = [r["health"] for r in rs]
                steps = rs[0]["params"]["steps"]
                lines.append(
                    f"| {n} | {k} | {len(rs)} | {100 * np.mean([x.get('slip_mean', 0) for x in h]):.2f}"
                    f" | {100 * np.max([x.get('slip_max', 0) for x in h]):.1f}"
                    f" | {np.mean([x.get('contacts', 0) for x in h]) / max(steps, 1):.0f}"
                    f" | {1000 * np.max([x.get('max_penetration', 0) for x in h]):.2f}"
                    f" | {np.max([x.get('max_tilt_deg', 0) for x in h]):.2f} |")
    lines += ["", *[f"![{p.stem}]({p.name})" for p in paths], ""]
    report = out_dir / "report.md"
    report.write_text("\n".join(lines))
    p_csv = out_dir / "comparison.csv"
    with open(p_csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)
    return [report, p_csv, *paths]
