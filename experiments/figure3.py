"""Figure 3 of the paper (and the summary table) from the paper grid.

    python experiments/figure3.py [--out sweeps/paper] [--workers 2]

Runs (or resumes) experiments/paper.toml, then draws Figure 3 per N and backend, Figure 2
and the t = 400/1200/2000 table into OUT/plots.
"""

import argparse
import sys
from pathlib import Path

from dwknn_mj.analysis import plot_sweep
from dwknn_mj.sweep import run_sweep

HERE = Path(__file__).parent

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(HERE / "paper.toml"))
    ap.add_argument("--out", default="sweeps/paper")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    rc = run_sweep(a.grid, a.out, workers=a.workers)
    for p in plot_sweep(a.out):
        print("wrote", p)
    sys.exit(rc)
