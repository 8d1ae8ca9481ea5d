"""Figure 3 of the paper from a sweep, optionally over a reference band, and ``plot_sweep``.

Figure 3 is the median and interquartile band over seeds of F_w, F_ag and AMDE against
time, a panel per metric and a line per K, one figure per backend, N and controller (and
per value of any other grid key). With a reference (``--reference argos``) a second
figure per N puts, for each K, the reference's median and interquartile band in grey
under each backend's, so that both backends are read against the same band.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..reference import REFERENCE_METRICS, load_reference
from .sweepdata import (
    backend_order,
    band,
    canonical_key,
    controller_label,
    default_out,
    group_runs,
    load_sweeps,
    metric_columns,
    metric_label,
    output_dir,
    plt,
    resolve_steps,
    safe_name,
    slug,
    step_axis_label,
)
from .tables import summary_table, table_keys

FIGURE3_METRICS = ("fw", "fag", "amde")
BACKEND_COLOURS = {"kinematic": "tab:blue", "dynamic": "tab:orange"}


def _figure3_metrics(runs: list[dict]) -> list[str]:
    present = metric_columns(runs)
    chosen = [m for m in FIGURE3_METRICS if m in present]
    return chosen or present


def figure3_panel(runs: list[dict], title: str):
    """The Figure 3 layout for one group of runs: a panel per metric, a line per K."""
    pyplot = plt()
    metrics = _figure3_metrics(runs)
    fig, axes = pyplot.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.4), squeeze=False)
    dt = runs[0]["params"]["dt"]
    by_k = group_runs(runs, ["k"])
    for ax, m in zip(axes[0], metrics, strict=True):
        for (k,), rs in by_k.items():
            med, lo, hi = band([r["metrics"][m] for r in rs])
            t = np.arange(len(med))
            ax.plot(t, med, lw=1.3, label=(f"K = {k} " if k is not None else "") + f"({len(rs)} runs)")
            ax.fill_between(t, lo, hi, alpha=0.25)
        ax.set_xlabel(step_axis_label(dt))
        ax.set_ylabel(metric_label(m))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure3(runs: list[dict], out_dir: Path) -> list[Path]:
    """One figure per (backend, N, controller, other grid keys): panels per metric."""
    pyplot = plt()
    extra = [k for k in table_keys(runs) if k not in ("backend", "n", "k", "controller")
             and canonical_key(k) != "controller.k"]
    paths = []
    for gvals, rs in group_runs(runs, ["backend", "n", "controller", *extra]).items():
        backend, n, ctrl, *rest = gvals
        more = dict(zip(extra, rest, strict=True))
        shown = "".join(f", {k} = {v}" for k, v in more.items())
        fig = figure3_panel(rs, f"{controller_label(ctrl)}, {backend} backend, N = {n}{shown}: "
                            "median and IQR over seeds")
        name = safe_name(f"figure3_{backend}_n{n}_{str(ctrl).rsplit(':', 1)[-1]}") + \
            (f"_{slug(more)}" if more else "")
        p = out_dir / f"{name}.png"
        fig.savefig(p, dpi=150)
        fig.savefig(p.with_suffix(".pdf"))
        pyplot.close(fig)
        paths.append(p)
    return paths


def figure3_reference(runs: list[dict], reference: str, out_dir: Path) -> list[Path]:
    """Per N: rows K, columns F_w / F_ag / AMDE; the reference's median and IQR in grey,
    each backend's on top. Only runs with the paper's parameters are drawn."""
    from .validate import paper_parameter_runs

    pyplot = plt()
    ref = load_reference(reference)
    ref_name = {"argos": "ARGoS"}.get(reference, reference)
    runs, _ = paper_parameter_runs(runs)
    runs = [r for r in runs if (r["params"]["n"], r["params"]["k"]) in ref]
    if not runs:
        raise FileNotFoundError(f"no DW-KNN runs with the paper's parameters for a {ref_name} "
                                "reference case (N = 50, 100, 150; K = 2..5)")
    dt = runs[0]["params"]["dt"]
    paths = []
    for (n,), rs_n in group_runs(runs, ["n"]).items():
        by_k = group_runs(rs_n, ["k"])
        fig, axes = pyplot.subplots(len(by_k), len(REFERENCE_METRICS), squeeze=False,
                                    figsize=(4 * len(REFERENCE_METRICS), 2.6 * len(by_k)))
        for row, ((k,), rs) in zip(axes, by_k.items(), strict=True):
            case = ref[(n, k)]
            for ax, m in zip(row, REFERENCE_METRICS, strict=True):
                ax.fill_between(case.step, case.q25[m], case.q75[m], color="0.6", alpha=0.45,
                                lw=0, label=f"{ref_name} IQR")
                ax.plot(case.step, case.median[m], color="k", lw=1.4,
                        label=f"{ref_name} median ({int(case.nseeds.max())} seeds)")
                for (backend,), rb in sorted(group_runs(rs, ["backend"]).items(),
                                             key=lambda kv: backend_order(kv[0][0])):
                    med, lo, hi = band([r["metrics"][m] for r in rb])
                    t = np.arange(len(med))
                    colour = BACKEND_COLOURS.get(backend)
                    ax.plot(t, med, lw=1.1, color=colour, label=f"{backend} ({len(rb)} seeds)")
                    ax.fill_between(t, lo, hi, color=colour, alpha=0.2, lw=0)
                ax.set_ylabel(f"{metric_label(m)}, K = {k}")
                ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel(step_axis_label(dt))
        axes[0][0].legend(fontsize=7)
        fig.suptitle(f"DW-KNN, N = {n}: median and IQR over seeds against {ref_name}")
        fig.tight_layout()
        p = out_dir / f"figure3_{reference}_n{n}.png"
        fig.savefig(p, dpi=130)
        fig.savefig(p.with_suffix(".pdf"))
        pyplot.close(fig)
        paths.append(p)
    return paths


def _has_links(run_dir: Path) -> bool:
    with np.load(run_dir / "trajectory.npz") as z:  # lists the arrays, loads none
        return "links" in z.files


def plot_sweep(sweep_dir: str | Path | Sequence[str | Path], out: str | Path | None = None,
               reference: str | None = None, at: list[int] | None = None) -> list[Path]:
    """Figure 3 per group, Figure 2 (K = 3 or the first K, lowest seed, per backend), the
    summary tables at ``at`` (default: see :func:`.sweepdata.resolve_steps`), and with a
    ``reference`` the overlaid Figure 3 and the validation report (at ``at`` too when
    given). Everything that can be refused is checked before anything is written."""
    from ..render.figures import figure2
    from .validate import check_validation, validate_sweep

    runs = load_sweeps(sweep_dir)
    steps = resolve_steps(runs, at)  # refuse bad times before anything is written
    if reference is not None:
        check_validation(runs, reference, at)
    out_dir = Path(out) if out else default_out(sweep_dir, "plots")
    output_dir(out_dir)
    paths = figure3(runs, out_dir)
    paths += summary_table(runs, out_dir, list(steps))
    if reference is not None:
        paths += figure3_reference(runs, reference, out_dir)
        paths += validate_sweep(sweep_dir, reference, at=at, out=out_dir)
    # Figure 2 is the paper's snapshot figure of links and densities: drawn for the runs
    # that recorded links (the DW-KNN family).
    with_links = [r for r in runs if _has_links(r["dir"])]
    for (backend,), rb in group_runs(with_links, ["backend"]).items():
        pick = []
        for (_n,), cands in group_runs(rb, ["n"]).items():
            ks = sorted({r["params"]["k"] for r in cands})
            k = 3 if 3 in ks else ks[0]
            cands = sorted((r for r in cands if r["params"]["k"] == k),
                           key=lambda r: (r["params"]["controller"] != "dwknn", r["params"]["seed"]))
            pick.append(cands[0]["dir"])
        at2 = tuple(sorted({0, *steps}))
        paths += figure2(pick, out_dir / f"figure2_{backend}", steps=at2)
    return paths
