"""Figure 3 of the paper (and the summary table) from the paper grid.

    python experiments/figure3.py [--out sweeps/paper] [--workers 2]

Runs (or resumes) experiments/paper.toml, then draws Figure 3 per N and backend, Figure 2
and the step 400/1200/2000 tables into OUT/plots, with the ARGoS reference band drawn under
both backends (figure3_argos_n<N>.png) and the validation report (validation.md/.csv);
``--no-reference`` leaves the reference out.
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
    ap.add_argument("--no-reference", action="store_true", help="no ARGoS band or validation")
    a = ap.parse_args()
    rc = run_sweep(a.grid, a.out, workers=a.workers)
    for p in plot_sweep(a.out, reference=None if a.no_reference else "argos"):
        print("wrote", p)
    sys.exit(rc)
