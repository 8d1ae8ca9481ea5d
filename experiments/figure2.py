"""Figure 2 of the paper: the swarm at t = 0, 400, 1200, 2000 for N = 50, 100, 150, K = 3.

    python experiments/figure2.py [--backend kinematic] [--out figure2]
"""

import argparse
from pathlib import Path

from dwknn_mj import make_config, simulate
from dwknn_mj.render.figures import figure2
from dwknn_mj.results import run_status, write_run

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="kinematic", choices=["kinematic", "dynamic"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", default="runs/figure2")
    ap.add_argument("--out", default="figure2")
    a = ap.parse_args()
    dirs = []
    for n in (50, 100, 150):
        d = Path(a.runs) / f"{a.backend}-n{n}-k3-seed{a.seed}"
        if run_status(d) != "complete":
            write_run(simulate(make_config(n=n, k=3, seed=a.seed, backend=a.backend)), d)
        dirs.append(d)
    for p in figure2(dirs, a.out):
        print("wrote", p)
