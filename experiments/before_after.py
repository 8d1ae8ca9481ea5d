"""Paired before/after check of a change that must not move the science (issue 14).

    python experiments/before_after.py BEFORE_DIR AFTER_DIR [--steps 400 1200 2000]
                                       [--columns fw amde] [--bounds 0.005 0.003]

BEFORE_DIR and AFTER_DIR each hold one run folder per seed, with the same folder names
(e.g. s0 ... s24, made by ``dwknn run --seed S --out DIR/sS`` with the old and the new
code). For every metrics.csv column asked for and every step, the paired differences
(after - before, by seed) get a percentile-bootstrap 95 % interval (analysis.paired_stats).
A column passes at a step when the interval includes 0 or lies within +-bound.
Exit code 0 when every check passes, 1 otherwise; 2 on bad input.
"""

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from dwknn_mj.analysis import paired_stats


def read_metrics(run: Path) -> dict[str, np.ndarray]:
    """metrics.csv of a run folder as columns (whatever columns it has)."""
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--steps", type=int, nargs="+", default=[400, 1200, 2000])
    ap.add_argument("--columns", nargs="+", default=["fw", "amde"])
    ap.add_argument("--bounds", type=float, nargs="+", default=[0.005, 0.003])
    a = ap.parse_args(argv)
    before, after = Path(a.before), Path(a.after)
    if len(a.bounds) != len(a.columns):
        print("error: --bounds needs one value per column", file=sys.stderr)
        return 2
    names = sorted({p.name for p in before.iterdir() if (p / "metrics.csv").is_file()}
                   & {p.name for p in after.iterdir() if (p / "metrics.csv").is_file()})
    if len(names) < 2:
        print(f"error: fewer than 2 run folders common to {before} and {after}", file=sys.stderr)
        return 2
    pairs = [(read_metrics(before / n), read_metrics(after / n)) for n in names]
    ok = True
    print(f"{len(names)} paired runs; after - before; bootstrap 95 % CI of the mean")
    print(f"{'column':<8}{'step':>6}{'mean before':>13}{'mean diff':>12}{'CI low':>11}"
          f"{'CI high':>11}{'bound':>8}  verdict")
    for col, bound in zip(a.columns, a.bounds, strict=True):
        for step in a.steps:
            try:
                b = np.array([p[0][col][step] for p in pairs])
                d = np.array([p[1][col][step] for p in pairs]) - b
            except (KeyError, IndexError):
                print(f"error: no column {col!r} at step {step} in every run", file=sys.stderr)
                return 2
            s = paired_stats(d)
            lo, hi = s["ci_low"], s["ci_high"]
            passed = (lo <= 0 <= hi) or (-bound <= lo and hi <= bound)
            ok &= passed
            print(f"{col:<8}{step:>6}{np.nanmean(b):>13.5f}{s['mean_diff']:>12.5f}{lo:>11.5f}"
                  f"{hi:>11.5f}{bound:>8.3f}  {'ok' if passed else 'FAILS'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
