"""Kinematic vs dynamic: how much the physics changes the results (paired by seed).

    python experiments/kinematic_vs_dynamic.py [--n 50] [--seeds 25] [--out sweeps/kvd]

Runs both backends on the same seeds (same initial poses, same RAB noise and loss
streams) and writes OUT/compare-backend/report.md with curves, paired differences at the
last step (bootstrap 95 % CI, Wilcoxon p) and the dynamic runs' slip and collision counts.
"""

import argparse
import sys
from pathlib import Path

from dwknn_mj.analysis import compare
from dwknn_mj.sweep import run_sweep

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[50])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 3, 4, 5])
    ap.add_argument("--seeds", type=int, default=25)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default="sweeps/kinematic-vs-dynamic")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    grid = (f"[base]\nsteps = {a.steps}\n[grid]\nbackend = [\"kinematic\", \"dynamic\"]\n"
            f"n = {a.n}\nk = {a.k}\nseeds = {a.seeds}\n")
    Path(a.out).mkdir(parents=True, exist_ok=True)
    gfile = Path(a.out) / "grid.toml"
    if not gfile.exists():
        gfile.write_text(grid)
    rc = run_sweep(gfile, a.out, workers=a.workers)
    for p in compare(a.out, what="backend"):
        print("wrote", p)
    sys.exit(rc)
