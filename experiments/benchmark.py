"""Benchmark of the world/backends issue: ms per control step and real-time factor for
N = 50, 100, 150 on both backends, split into stepping (MuJoCo or kinematic), rays, and
the Python side (RAB, controller, metrics, bookkeeping). Medians of several repeats.

    python experiments/benchmark.py            # N = 50, 100, 150
    dwknn bench --sizes 50 150 500 1000       # the full scaling table
"""

import argparse

from dwknn_mj.bench import run_bench

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 150])
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--backends", nargs="+", default=["dynamic", "kinematic"])
    ap.add_argument("--csv", default=None)
    a = ap.parse_args()
    run_bench(a.backends, a.sizes, a.steps, a.repeats, a.csv)
